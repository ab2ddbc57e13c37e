//! The filter's settings, each declared once: name, type, unit, default, validation rule and
//! doc, in the single `filter_settings!` invocation below.
//!
//! From that one declaration the macro generates the [`FilterConfig`] struct, its
//! `Default`, [`FilterConfig::validate`], access by name ([`FilterConfig::get`] /
//! [`FilterConfig::set`]) and the table [`SETTINGS`] that the Python bindings read to build
//! a configuration from keyword arguments, a mapping or a settings object, and to publish
//! `FILTER_SETTINGS`. Adding a setting is one entry in the invocation (plus its use in the
//! filter); the bindings and the Python test that compares the layers follow from the table.
//!
//! Also here: [`FilterError`], every error a filter's construction or input can raise.

use std::fmt;

/// Which measurement equation the update uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasurementModel {
    /// The paper's 3-D point model (eqs. 6-9).
    Point,
    /// Its component along the surface normal (1-D, consistent).
    Normal,
}

impl MeasurementModel {
    /// The model names, as [`FilterConfig::set`] takes them (`"paper"` is also accepted, an
    /// alias of `"point"`).
    pub const NAMES: &'static [&'static str] = &["normal", "point"];

    /// The model's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Normal => "normal",
            Self::Point => "point",
        }
    }

    /// The model of a name: `"normal"`, `"point"` or its alias `"paper"`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "normal" => Some(Self::Normal),
            "point" | "paper" => Some(Self::Point),
            _ => None,
        }
    }
}

/// The value type of a setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingKind {
    /// A number.
    Float,
    /// A number, or none (the setting then follows another one).
    OptionalFloat,
    /// An integer.
    Int,
    /// A name.
    Str,
}

impl SettingKind {
    /// `"float"`, `"optional_float"`, `"int"` or `"str"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Float => "float",
            Self::OptionalFloat => "optional_float",
            Self::Int => "int",
            Self::Str => "str",
        }
    }

    /// What a value of this kind is, for error messages.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Float => "a number",
            Self::OptionalFloat => "a number or None",
            Self::Int => "an integer",
            Self::Str => "a string",
        }
    }
}

/// One setting's value, for access by name.
#[derive(Debug, Clone, PartialEq)]
pub enum SettingValue {
    Float(f64),
    OptionalFloat(Option<f64>),
    Int(i64),
    Str(String),
}

/// The values a setting accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    /// Finite and >= 0.
    FiniteNonNegative,
    /// Finite and > 0.
    FinitePositive,
    /// > 0 (infinity allowed: no limit).
    Positive,
    /// An integer >= 0 (enforced by the type).
    NonNegativeInt,
    /// One of these names.
    OneOf(&'static [&'static str]),
}

impl Rule {
    /// The rule in words, e.g. `"finite, >= 0"`.
    pub fn describe(self) -> String {
        match self {
            Self::FiniteNonNegative => "finite, >= 0".into(),
            Self::FinitePositive => "finite, > 0".into(),
            Self::Positive => "> 0".into(),
            Self::NonNegativeInt => "integer >= 0".into(),
            Self::OneOf(names) => format!("one of {}", names.join(", ")),
        }
    }

    /// Check a number against the rule (NaN fails every numeric rule).
    fn check(self, name: &'static str, value: f64) -> Result<(), FilterError> {
        let ok = match self {
            Self::FiniteNonNegative => value.is_finite() && value >= 0.0,
            Self::FinitePositive => value.is_finite() && value > 0.0,
            Self::Positive => value > 0.0,
            Self::NonNegativeInt | Self::OneOf(_) => true,
        };
        if ok {
            Ok(())
        } else {
            Err(FilterError::Config { name, value })
        }
    }
}

/// One row of the settings table.
#[derive(Debug, Clone, Copy)]
pub struct SettingSpec {
    /// Name (also the field of [`FilterConfig`] and the Python keyword).
    pub name: &'static str,
    pub kind: SettingKind,
    /// Unit, e.g. `"m"`; empty when dimensionless.
    pub unit: &'static str,
    pub rule: Rule,
    doc: &'static str,
}

impl SettingSpec {
    /// One-paragraph description (the field's doc comment).
    pub fn doc(&self) -> &'static str {
        self.doc.trim()
    }

    /// The default value.
    pub fn default_value(&self) -> SettingValue {
        FilterConfig::default().get(self.name).expect("every table row is a FilterConfig field")
    }
}

/// How a setting's Rust type converts to and from a [`SettingValue`] and applies its rule.
trait SettingType: Sized {
    const KIND: SettingKind;
    fn to_value(&self) -> SettingValue;
    fn from_value(name: &'static str, value: SettingValue) -> Result<Self, FilterError>;
    fn check(&self, name: &'static str, rule: Rule) -> Result<(), FilterError>;
}

impl SettingType for f64 {
    const KIND: SettingKind = SettingKind::Float;
    fn to_value(&self) -> SettingValue {
        SettingValue::Float(*self)
    }
    fn from_value(name: &'static str, value: SettingValue) -> Result<Self, FilterError> {
        match value {
            SettingValue::Float(v) | SettingValue::OptionalFloat(Some(v)) => Ok(v),
            SettingValue::Int(i) => Ok(i as f64),
            _ => Err(FilterError::SettingType { name, expected: Self::KIND }),
        }
    }
    fn check(&self, name: &'static str, rule: Rule) -> Result<(), FilterError> {
        rule.check(name, *self)
    }
}

impl SettingType for Option<f64> {
    const KIND: SettingKind = SettingKind::OptionalFloat;
    fn to_value(&self) -> SettingValue {
        SettingValue::OptionalFloat(*self)
    }
    fn from_value(name: &'static str, value: SettingValue) -> Result<Self, FilterError> {
        match value {
            SettingValue::OptionalFloat(v) => Ok(v),
            SettingValue::Float(v) => Ok(Some(v)),
            SettingValue::Int(i) => Ok(Some(i as f64)),
            SettingValue::Str(_) => Err(FilterError::SettingType { name, expected: Self::KIND }),
        }
    }
    fn check(&self, name: &'static str, rule: Rule) -> Result<(), FilterError> {
        match self {
            Some(v) => rule.check(name, *v),
            None => Ok(()),
        }
    }
}

impl SettingType for u32 {
    const KIND: SettingKind = SettingKind::Int;
    fn to_value(&self) -> SettingValue {
        SettingValue::Int(i64::from(*self))
    }
    fn from_value(name: &'static str, value: SettingValue) -> Result<Self, FilterError> {
        match value {
            SettingValue::Int(i) => u32::try_from(i).map_err(|_| FilterError::Config { name, value: i as f64 }),
            _ => Err(FilterError::SettingType { name, expected: Self::KIND }),
        }
    }
    fn check(&self, _: &'static str, _: Rule) -> Result<(), FilterError> {
        Ok(())
    }
}

impl SettingType for MeasurementModel {
    const KIND: SettingKind = SettingKind::Str;
    fn to_value(&self) -> SettingValue {
        SettingValue::Str(self.name().to_string())
    }
    fn from_value(name: &'static str, value: SettingValue) -> Result<Self, FilterError> {
        match value {
            SettingValue::Str(s) => Self::from_name(&s).ok_or(FilterError::SettingChoice { name, value: s }),
            _ => Err(FilterError::SettingType { name, expected: Self::KIND }),
        }
    }
    fn check(&self, _: &'static str, _: Rule) -> Result<(), FilterError> {
        Ok(())
    }
}

/// Declares the settings: each entry is `doc, name: type = default, unit, rule;` and
/// becomes a field of [`FilterConfig`], its default, its check in `validate` and its row of
/// [`SETTINGS`] (in declaration order).
macro_rules! filter_settings {
    ($(
        $(#[doc = $doc:literal])+
        $name:ident: $ty:ty = $default:expr, unit = $unit:literal, rule = $rule:expr;
    )+) => {
        /// Filter settings. Distances in metres, time in seconds. Each field is declared once,
        /// with its unit, default and rule, in `filter/config.rs`.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct FilterConfig {
            $( $(#[doc = $doc])+ pub $name: $ty, )+
        }

        impl Default for FilterConfig {
            fn default() -> Self {
                Self { $( $name: $default, )+ }
            }
        }

        /// Every setting, in declaration order.
        pub const SETTINGS: &[SettingSpec] = &[
            $( SettingSpec {
                name: stringify!($name),
                kind: <$ty as SettingType>::KIND,
                unit: $unit,
                rule: $rule,
                doc: concat!($($doc),+),
            }, )+
        ];

        impl FilterConfig {
            /// The value of setting `name`; `None` if there is no such setting.
            pub fn get(&self, name: &str) -> Option<SettingValue> {
                match name {
                    $( stringify!($name) => Some(SettingType::to_value(&self.$name)), )+
                    _ => None,
                }
            }

            /// Set setting `name`. A value of the wrong kind, a model name that does not
            /// exist or a negative count is an error here; ranges are checked by
            /// [`Self::validate`].
            pub fn set(&mut self, name: &str, value: SettingValue) -> Result<(), FilterError> {
                match name {
                    $( stringify!($name) => {
                        self.$name = SettingType::from_value(stringify!($name), value)?;
                        Ok(())
                    } )+
                    _ => Err(FilterError::UnknownSetting { name: name.to_string() }),
                }
            }

            /// Each setting against its own rule, in declaration order.
            fn check_each(&self) -> Result<(), FilterError> {
                $( SettingType::check(&self.$name, stringify!($name), $rule)?; )+
                Ok(())
            }
        }
    };
}

filter_settings! {
    /// Prior sigma of control-point east/north, metres.
    sigma_xy_m: f64 = 0.5, unit = "m", rule = Rule::FiniteNonNegative;
    /// Prior sigma of control-point height, metres.
    sigma_z_m: f64 = 2.0, unit = "m", rule = Rule::FinitePositive;
    /// Prior sigma of each bias component, metres.
    sigma_bias_m: f64 = 1.0, unit = "m", rule = Rule::FiniteNonNegative;
    /// Bias random walk, metres per sqrt(second).
    bias_walk_m_per_sqrt_s: f64 = 0.0, unit = "m/sqrt(s)", rule = Rule::FiniteNonNegative;
    /// Range noise sigma along the beam, metres.
    range_sigma_m: f64 = 0.05, unit = "m", rule = Rule::FiniteNonNegative;
    /// Horizontal (east, north) position noise sigma: navigation error, metres.
    position_sigma_m: f64 = 0.5, unit = "m", rule = Rule::FiniteNonNegative;
    /// Vertical position noise sigma: depth-sensor error plus terrain relief finer than the
    /// knots (rocks), metres; None = `position_sigma_m` (isotropic).
    vertical_sigma_m: Option<f64> = None, unit = "m", rule = Rule::FiniteNonNegative;
    /// Gate on the normal innovation's NIS (1 dof chi-square threshold).
    gate_chi2: f64 = 16.0, unit = "", rule = Rule::Positive;
    /// Prior correlation length in control-point spacings (0 = diagonal prior).
    prior_correlation_spacings: f64 = 1.0, unit = "control-point spacings", rule = Rule::FiniteNonNegative;
    /// Ranges above this are skipped, metres.
    max_range_m: f64 = 200.0, unit = "m", rule = Rule::Positive;
    /// Measurement model: "normal" (the component of eq. 6 along the surface normal) or
    /// "point" (the paper's 3-D eq. 6 literally; "paper" is an alias).
    model: MeasurementModel = MeasurementModel::Normal, unit = "", rule = Rule::OneOf(MeasurementModel::NAMES);
    /// After this many consecutive pings in which the gate rejects half the beams or more
    /// (at least two, or more than it uses), the map (not the DVL) is taken to be wrong there: the rejected beams' control points get their
    /// height variance raised to explain the innovations, and the beams are used. 0 = never.
    relock_pings: u32 = 5, unit = "pings", rule = Rule::NonNegativeInt;
    /// Sigma of the terrain relief finer than the knots, which the spline cannot represent
    /// and which is noise to it (added along the surface normal), metres: the fixed value,
    /// or the start and lower bound of the adaptive estimate when `noise_adapt_rate` > 0.
    relief_sigma_m: f64 = 0.0, unit = "m", rule = Rule::FiniteNonNegative;
    /// Step per beam of the adaptive relief estimate (robust covariance matching: the relief
    /// sigma is multiplied by exp(+-rate) until the median normalised normal innovation
    /// is that of a standard normal, 0.674); 0 = fixed.
    noise_adapt_rate: f64 = 0.0, unit = "per beam", rule = Rule::FiniteNonNegative;
    /// Upper bound of the adaptive relief sigma, metres.
    relief_sigma_max_m: f64 = 5.0, unit = "m", rule = Rule::FinitePositive;
    /// Correlation length of the relief noise, metres: consecutive pings see the same rocks,
    /// so each ping's relief variance is divided by min(1, distance moved / this length)
    /// (one independent look per length travelled). 0 = white (no tempering).
    relief_correlation_m: f64 = 0.0, unit = "m", rule = Rule::FiniteNonNegative;
    /// Smallest factor the adaptive noise estimate may scale the position noise by
    /// (`position_sigma_m`, `vertical_sigma_m`) once the relief sigma is at its floor: where the
    /// navigation is better than its stated sigma the normalised innovations are too small,
    /// and the estimate steps the position noise down until their median is 0.674 (and back
    /// up to the stated sigmas before it raises the relief). At most 1 takes effect; 1 = the
    /// stated sigmas always.
    noise_scale_min: f64 = 1.0, unit = "", rule = Rule::FinitePositive;
    /// Time constant of a first-order Gauss-Markov bias, seconds: B decays toward zero and its
    /// sigma toward `sigma_bias_m` (a navigation error its fixes bound); 0 = the random walk of
    /// `bias_walk_m_per_sqrt_s`.
    bias_time_constant_s: f64 = 0.0, unit = "s", rule = Rule::FiniteNonNegative;
    /// Correlation length of the navigation error along the track, metres: as for the relief,
    /// each ping's position variance is divided by min(1, distance moved / this length) in
    /// the update (the gate, NIS and the adaptive estimate use it undivided). 0 = white.
    navigation_correlation_m: f64 = 0.0, unit = "m", rule = Rule::FiniteNonNegative;
    /// The spline command holds its heading where the heading's own one-sigma uncertainty
    /// (from the covariance of the control points under the vehicle) exceeds this, degrees:
    /// a heading the map does not know is not a reason to turn. Infinity = never.
    max_heading_sigma_deg: f64 = f64::INFINITY, unit = "deg", rule = Rule::Positive;
    /// How fast the spline command's heading may follow a change of the map under the
    /// vehicle, degrees per second: what the map learns there, and the return after a hold.
    /// The map's own turn along the track (its heading here against the previous command's
    /// point, on the same map) passes unlimited. Needs the command's time. Infinity = no limit.
    max_heading_learning_deg_s: f64 = f64::INFINITY, unit = "deg/s", rule = Rule::Positive;
}

impl FilterConfig {
    /// The table row of setting `name`.
    pub fn spec(name: &str) -> Option<&'static SettingSpec> {
        SETTINGS.iter().find(|s| s.name == name)
    }

    /// The vertical position noise sigma in use: `vertical_sigma_m`, or `position_sigma_m`
    /// when that is not set.
    pub fn vertical_sigma(&self) -> f64 {
        self.vertical_sigma_m.unwrap_or(self.position_sigma_m)
    }

    /// A copy with every optional setting resolved to the value in use.
    pub fn resolved(&self) -> Self {
        Self { vertical_sigma_m: Some(self.vertical_sigma()), ..*self }
    }

    /// Every setting against its rule (in declaration order), then: `noise_adapt_rate` <= 1,
    /// and the measurement noise must not be zero (range, position and vertical sigma not
    /// all 0).
    pub fn validate(&self) -> Result<(), FilterError> {
        self.check_each()?;
        if self.noise_adapt_rate > 1.0 {
            return Err(FilterError::Config { name: "noise_adapt_rate", value: self.noise_adapt_rate });
        }
        if self.range_sigma_m == 0.0 && self.position_sigma_m == 0.0 && self.vertical_sigma() == 0.0 {
            return Err(FilterError::Config { name: "range_sigma_m", value: 0.0 });
        }
        Ok(())
    }
}

/// What is wrong with a filter's construction or an update's input.
#[derive(Debug, Clone, PartialEq)]
pub enum FilterError {
    /// A configuration value out of range.
    Config { name: &'static str, value: f64 },
    /// A setting name that does not exist.
    UnknownSetting { name: String },
    /// A setting given a value of the wrong kind.
    SettingType { name: &'static str, expected: SettingKind },
    /// A setting given a name it does not know (the measurement model).
    SettingChoice { name: &'static str, value: String },
    /// A state or covariance of the wrong size.
    Size { name: &'static str, expected: usize, got: usize },
    /// A non-finite number in an input.
    NonFinite { name: &'static str, index: usize, value: f64 },
    /// The prior covariance is not symmetric positive semi-definite on its diagonal.
    Covariance { index: usize, value: f64 },
    /// Directions and ranges of different lengths.
    Beams { directions: usize, ranges: usize },
    /// A per-ray input (`name`) of the batch update with `got` entries for `rays` rays.
    Rays { name: &'static str, rays: usize, got: usize },
    /// Time step negative or not finite.
    TimeStep { dt_s: f64 },
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config { name, value } => {
                // The rule in words; the two cross-setting checks of `validate` say theirs.
                let rule = match *name {
                    "noise_adapt_rate" if *value > 1.0 => "in [0, 1]".to_string(),
                    "range_sigma_m" if *value == 0.0 => {
                        "not 0 while position_sigma_m and vertical_sigma_m are 0".to_string()
                    }
                    _ => FilterConfig::spec(name).map_or_else(String::new, |s| s.rule.describe()),
                };
                write!(f, "{name} = {value} is out of range")?;
                if !rule.is_empty() {
                    write!(f, " (must be {rule})")?;
                }
                Ok(())
            }
            Self::UnknownSetting { name } => {
                let names: Vec<&str> = SETTINGS.iter().map(|s| s.name).collect();
                write!(f, "unknown filter setting '{name}'; valid: {}", names.join(", "))
            }
            Self::SettingType { expected, .. } => write!(f, "expected {}", expected.describe()),
            Self::SettingChoice { value, .. } => {
                let names: Vec<String> = MeasurementModel::NAMES.iter().map(|n| format!("'{n}'")).collect();
                write!(f, "expected {}, got {value:?}", names.join(" or "))
            }
            Self::Size { name, expected, got } => write!(f, "{name} must have {expected} entries, got {got}"),
            Self::NonFinite { name, index, value } => write!(f, "{name}[{index}] is not finite ({value})"),
            Self::Covariance { index, value } => {
                write!(f, "covariance diagonal entry {index} is negative or not finite ({value})")
            }
            Self::Beams { directions, ranges } => {
                write!(f, "got {directions} beam directions but {ranges} ranges")
            }
            Self::Rays { name, rays, got } => {
                write!(f, "{name} must have one entry per ray ({rays} rays), got {got}")
            }
            Self::TimeStep { dt_s } => write!(f, "dt_s must be finite and >= 0, got {dt_s}"),
        }
    }
}

impl std::error::Error for FilterError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_matches_the_struct_and_its_defaults() {
        let names: Vec<&str> = SETTINGS.iter().map(|s| s.name).collect();
        assert_eq!(
            names,
            [
                "sigma_xy_m",
                "sigma_z_m",
                "sigma_bias_m",
                "bias_walk_m_per_sqrt_s",
                "range_sigma_m",
                "position_sigma_m",
                "vertical_sigma_m",
                "gate_chi2",
                "prior_correlation_spacings",
                "max_range_m",
                "model",
                "relock_pings",
                "relief_sigma_m",
                "noise_adapt_rate",
                "relief_sigma_max_m",
                "relief_correlation_m",
                "noise_scale_min",
                "bias_time_constant_s",
                "navigation_correlation_m",
                "max_heading_sigma_deg",
                "max_heading_learning_deg_s",
            ]
        );
        let d = FilterConfig::default();
        assert_eq!(d.get("sigma_z_m"), Some(SettingValue::Float(2.0)));
        assert_eq!(d.get("vertical_sigma_m"), Some(SettingValue::OptionalFloat(None)));
        assert_eq!(d.get("model"), Some(SettingValue::Str("normal".into())));
        assert_eq!(d.get("relock_pings"), Some(SettingValue::Int(5)));
        assert_eq!(d.vertical_sigma(), 0.5);
        assert!(SETTINGS.iter().all(|s| !s.doc().is_empty() && !s.doc().starts_with(' ')));
        assert!(d.validate().is_ok());
        // Every row round-trips through set/get.
        let mut c = FilterConfig::default();
        for s in SETTINGS {
            c.set(s.name, s.default_value()).unwrap();
        }
        assert_eq!(c, d);
    }

    #[test]
    fn set_and_validate_name_the_setting() {
        let mut c = FilterConfig::default();
        c.set("sigma_z_m", SettingValue::Float(-1.0)).unwrap();
        assert_eq!(c.validate(), Err(FilterError::Config { name: "sigma_z_m", value: -1.0 }));
        assert_eq!(c.validate().unwrap_err().to_string(), "sigma_z_m = -1 is out of range (must be finite, > 0)");
        let mut c = FilterConfig::default();
        c.set("sigma_z_m", SettingValue::Float(0.0)).unwrap();
        assert!(c.validate().is_err());
        c.sigma_z_m = 1.0;
        c.gate_chi2 = f64::INFINITY;
        c.max_range_m = f64::NAN;
        assert_eq!(c.validate().unwrap_err().to_string().split(' ').next(), Some("max_range_m"));
        assert!(matches!(c.set("nope", SettingValue::Float(1.0)), Err(FilterError::UnknownSetting { .. })));
        assert!(matches!(c.set("model", SettingValue::Float(1.0)), Err(FilterError::SettingType { .. })));
        assert!(matches!(c.set("relock_pings", SettingValue::Int(-1)), Err(FilterError::Config { .. })));
        assert!(matches!(c.set("model", SettingValue::Str("plane".into())), Err(FilterError::SettingChoice { .. })));
        c.set("model", SettingValue::Str("paper".into())).unwrap();
        assert_eq!(c.model, MeasurementModel::Point);
        let zero = FilterConfig { range_sigma_m: 0.0, position_sigma_m: 0.0, ..Default::default() };
        assert_eq!(zero.validate(), Err(FilterError::Config { name: "range_sigma_m", value: 0.0 }));
        assert!(FilterConfig { vertical_sigma_m: Some(0.1), ..zero }.validate().is_ok());
        assert!(FilterConfig { vertical_sigma_m: Some(-0.1), ..Default::default() }.validate().is_err());
    }
}

/// Settings as they come from outside (a settings file, a Python dict) against the filter.
#[cfg(test)]
mod fuzz {
    use super::*;
    use crate::filter::SplineTerrainFilter;
    use crate::spline::surface::tests::height_field;
    use proptest::prelude::*;

    /// Numbers that break rules or arithmetic, ordinary ones, and any bit pattern.
    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            2 => prop::sample::select(vec![
                0.0,
                -0.0,
                -1.0,
                5e-324,
                1e-300,
                1e6,
                1e300,
                f64::MAX,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NAN,
            ]),
            3 => 0.0f64..20.0,
            1 => any::<f64>(),
        ]
    }

    fn value() -> impl Strategy<Value = SettingValue> {
        let names = vec!["normal", "point", "paper", "Normal", "", "plane"];
        prop_oneof![
            number().prop_map(SettingValue::Float),
            proptest::option::of(number()).prop_map(SettingValue::OptionalFloat),
            prop_oneof![-3i64..50, any::<i64>()].prop_map(SettingValue::Int),
            prop_oneof![prop::sample::select(names).prop_map(String::from), ".{0,8}"].prop_map(SettingValue::Str),
        ]
    }

    fn name() -> impl Strategy<Value = String> {
        let names: Vec<&str> = SETTINGS.iter().map(|s| s.name).collect();
        prop_oneof![9 => prop::sample::select(names).prop_map(String::from), 1 => "[a-z_]{0,12}"]
    }

    fn kind(v: &SettingValue) -> SettingKind {
        match v {
            SettingValue::Float(_) => SettingKind::Float,
            SettingValue::OptionalFloat(_) => SettingKind::OptionalFloat,
            SettingValue::Int(_) => SettingKind::Int,
            SettingValue::Str(_) => SettingKind::Str,
        }
    }

    /// Every number of the configuration is at most 1e6 in size or infinite (squares and
    /// products of such settings stay finite).
    fn moderate(c: &FilterConfig) -> bool {
        SETTINGS.iter().all(|s| match c.get(s.name) {
            Some(SettingValue::Float(v)) | Some(SettingValue::OptionalFloat(Some(v))) => {
                v.abs() <= 1e6 || v == f64::INFINITY
            }
            _ => true,
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Any name given any value is taken or refused with an error, never a panic; a taken
        /// value reads back as its setting's kind. A configuration that validates builds a
        /// filter and runs pings (ranges good, NaN, zero and huge) without a panic, and, when
        /// its numbers are moderate, keeps the state and covariance finite.
        #[test]
        fn any_settings_are_refused_or_run(sets in proptest::collection::vec((name(), value()), 1..6)) {
            let mut c = FilterConfig::default();
            for (n, v) in &sets {
                if c.set(n, v.clone()).is_ok() {
                    let spec = FilterConfig::spec(n).expect("a taken name is a setting");
                    prop_assert_eq!(kind(&c.get(n).unwrap()), spec.kind);
                }
            }
            if c.validate().is_err() {
                return Ok(());
            }
            let plane = |x: f64, y: f64| 0.1 * x - 0.05 * y - 30.0;
            let built = SplineTerrainFilter::new(height_field(6, 6, 60.0, 60.0, plane), c);
            let moderate = moderate(&c);
            let mut f = match built {
                Ok(f) => f,
                Err(e) => {
                    prop_assert!(!moderate, "{c:?} validates but builds no filter: {e}");
                    return Ok(());
                }
            };
            let dirs = [[0.35, 0.35, -0.87], [-0.35, 0.35, -0.87], [-0.35, -0.35, -0.87], [0.35, -0.35, -0.87]];
            for k in 0..8usize {
                let p = [20.0 + 2.0 * k as f64, 30.0, -22.0];
                // The truth is the prior plane 1 m lower.
                let mut r = dirs.map(|d| (plane(p[0], p[1]) - 1.0 - p[2]) / (d[2] - 0.1 * d[0] + 0.05 * d[1]));
                r[k % 4] = [f64::NAN, 0.0, 1e9, r[0]][k / 2 % 4];
                f.predict(0.5).unwrap();
                prop_assert!(f.update(&p, &dirs, &r).is_ok());
            }
            if moderate {
                prop_assert!(f.state().iter().all(|v| v.is_finite()), "{c:?}: non-finite state");
                prop_assert!(f.covariance().iter().all(|v| v.is_finite()), "{c:?}: non-finite covariance");
            }
        }
    }
}
