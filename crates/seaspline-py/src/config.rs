//! The single mapping between Python and the core's `FilterConfig`.
//!
//! Every constructor that takes filter settings (`SplineTerrainFilter(...)`,
//! `SplineTerrainFilter.from_state(...)`, `validate_filter_settings`) goes through
//! [`filter_config`], and the `config` getter and `FILTER_SETTINGS` are built here, all from
//! the core's table `seaspline_core::filter::SETTINGS`. No setting is named in this file:
//! a setting added to the core's table is read, reported and published without an edit here.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyMapping, PyTuple};
use seaspline_core::filter::{FilterConfig, FilterError, SettingKind, SettingSpec, SettingValue, SETTINGS};

use crate::error::{self, invalid};

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A Python value as the setting's kind; the wrong type is an error naming the setting.
fn to_value(spec: &SettingSpec, obj: &Bound<'_, PyAny>) -> PyResult<SettingValue> {
    let wrong = |_| invalid(spec.name, format!("expected {}, got {}", spec.kind.describe(), type_name(obj)));
    Ok(match spec.kind {
        SettingKind::Float => SettingValue::Float(obj.extract::<f64>().map_err(wrong)?),
        SettingKind::OptionalFloat if obj.is_none() => SettingValue::OptionalFloat(None),
        SettingKind::OptionalFloat => SettingValue::OptionalFloat(Some(obj.extract::<f64>().map_err(wrong)?)),
        SettingKind::Int => SettingValue::Int(obj.extract::<i64>().map_err(wrong)?),
        SettingKind::Str => SettingValue::Str(obj.extract::<String>().map_err(wrong)?),
    })
}

/// A setting's value as a Python object (None for an unset optional setting).
fn to_py<'py>(py: Python<'py>, value: SettingValue) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        SettingValue::Float(v) | SettingValue::OptionalFloat(Some(v)) => v.into_pyobject(py)?.into_any(),
        SettingValue::OptionalFloat(None) => py.None().into_bound(py),
        SettingValue::Int(v) => v.into_pyobject(py)?.into_any(),
        SettingValue::Str(v) => v.into_pyobject(py)?.into_any(),
    })
}

/// Set one setting by name from a Python value.
fn apply(cfg: &mut FilterConfig, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
    let spec = FilterConfig::spec(name)
        .ok_or_else(|| error::filter(FilterError::UnknownSetting { name: name.to_string() }))?;
    cfg.set(spec.name, to_value(spec, obj)?).map_err(error::filter)
}

/// The filter configuration of `settings` and `overrides`: the core's defaults, then every
/// setting `settings` holds (a mapping: by key, the keys a subset of the setting names; any
/// other object, e.g. `seaspline.settings.FilterSettings`: every setting by attribute; a
/// None optional setting is unset), then each keyword override by name. An unknown name or
/// a value of the wrong type is an `InvalidInputError` naming it; ranges are checked when
/// the filter is built (`FilterConfig::validate`).
pub fn filter_config(
    settings: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<FilterConfig> {
    let mut cfg = FilterConfig::default();
    if let Some(s) = settings.filter(|s| !s.is_none()) {
        if let Ok(map) = s.cast::<PyMapping>() {
            for item in map.items()?.iter() {
                let (key, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
                let name: String = key
                    .extract()
                    .map_err(|_| invalid("settings", format!("keys must be setting names, got {}", type_name(&key))))?;
                apply(&mut cfg, &name, &value)?;
            }
        } else {
            for spec in SETTINGS {
                let value = s.getattr(spec.name).map_err(|_| {
                    invalid(
                        "settings",
                        format!(
                            "expected a FilterSettings or a mapping of setting names; {} has no attribute {:?}",
                            type_name(s),
                            spec.name
                        ),
                    )
                })?;
                apply(&mut cfg, spec.name, &value)?;
            }
        }
    }
    if let Some(kw) = overrides {
        for (key, value) in kw.iter() {
            let name: String = key.extract()?;
            apply(&mut cfg, &name, &value)?;
        }
    }
    Ok(cfg)
}

/// The settings as a dict, one entry per setting in table order, optional settings resolved
/// to the value in use (so a saved `config` rebuilds the same filter).
pub fn config_dict<'py>(py: Python<'py>, cfg: &FilterConfig) -> PyResult<Bound<'py, PyDict>> {
    let resolved = cfg.resolved();
    let d = PyDict::new(py);
    for spec in SETTINGS {
        let value = resolved.get(spec.name).expect("every table row is a FilterConfig field");
        d.set_item(spec.name, to_py(py, value)?)?;
    }
    Ok(d)
}

/// `FILTER_SETTINGS`: one `(name, type, unit, default, doc)` tuple per setting, in table
/// order; type is "float", "optional_float", "int" or "str"; the doc ends with the rule.
pub fn settings_table(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
    let rows = SETTINGS
        .iter()
        .map(|spec| {
            let doc = format!("{} Valid: {}.", spec.doc(), spec.rule.describe());
            let row: (&str, &str, &str, Bound<'_, PyAny>, String) =
                (spec.name, spec.kind.name(), spec.unit, to_py(py, spec.default_value())?, doc);
            row.into_pyobject(py)
        })
        .collect::<PyResult<Vec<_>>>()?;
    PyTuple::new(py, rows)
}

/// Check filter settings as a filter's constructor would, without building one: `settings`
/// is a `FilterSettings` or a mapping of setting names. Raises `InvalidInputError` naming
/// the setting and its value.
#[pyfunction]
pub fn validate_filter_settings(settings: &Bound<'_, PyAny>) -> PyResult<()> {
    filter_config(Some(settings), None)?.validate().map_err(error::filter)
}
