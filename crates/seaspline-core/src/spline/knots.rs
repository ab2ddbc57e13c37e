//! Knot vectors: clamped uniform construction, validation, Greville abscissae, and the
//! number of control points for an extent at a given spatial density (paper sec. 4.2).

use std::fmt;

/// Highest polynomial degree the core supports (fixed-size scratch arrays are sized by it).
pub const MAX_DEGREE: usize = 5;

/// What is wrong with a knot vector or a degree.
#[derive(Debug, Clone, PartialEq)]
pub enum KnotError {
    /// Degree outside 1..=MAX_DEGREE.
    Degree { degree: usize },
    /// Fewer control points than degree + 1.
    TooFewControlPoints { n_ctrl: usize, degree: usize },
    /// Knot vector length is not n_ctrl + degree + 1.
    Length { len: usize, expected: usize },
    /// A knot is NaN or infinite.
    NonFinite { index: usize, value: f64 },
    /// `knots[index] < knots[index - 1]`.
    Decreasing { index: usize, value: f64, previous: f64 },
    /// The parameter domain [t_p, t_{n+1}] is empty.
    EmptyDomain { start: f64, end: f64 },
    /// An interior knot repeats more than `degree` times (the surface would break).
    Multiplicity { value: f64, multiplicity: usize, degree: usize },
    /// A control-point density or extent that is not a positive finite number.
    Density { cp_per_km: f64, extent_m: f64 },
}

impl fmt::Display for KnotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Degree { degree } => {
                write!(f, "degree must be in 1..={MAX_DEGREE}, got {degree}")
            }
            Self::TooFewControlPoints { n_ctrl, degree } => {
                write!(f, "need at least degree + 1 = {} control points per direction, got {n_ctrl}", degree + 1)
            }
            Self::Length { len, expected } => {
                write!(f, "knot vector must have n_ctrl + degree + 1 = {expected} knots, got {len}")
            }
            Self::NonFinite { index, value } => write!(f, "knot {index} is not finite ({value})"),
            Self::Decreasing { index, value, previous } => {
                write!(f, "knots must be non-decreasing: knot {index} = {value} < knot {} = {previous}", index - 1)
            }
            Self::EmptyDomain { start, end } => {
                write!(f, "knot vector has an empty parameter domain [{start}, {end}]")
            }
            Self::Multiplicity { value, multiplicity, degree } => {
                write!(f, "interior knot {value} repeats {multiplicity} times, more than the degree {degree}")
            }
            Self::Density { cp_per_km, extent_m } => write!(
                f,
                "cp_per_km and extent_m must be positive and finite, got cp_per_km = {cp_per_km}, extent_m = {extent_m}"
            ),
        }
    }
}

impl std::error::Error for KnotError {}

/// Check a degree against the supported range.
pub fn check_degree(degree: usize) -> Result<(), KnotError> {
    if degree == 0 || degree > MAX_DEGREE {
        return Err(KnotError::Degree { degree });
    }
    Ok(())
}

/// Clamped uniform knot vector on [0, 1] for `n_ctrl` control points of degree `degree`.
///
/// Returns `n_ctrl + degree + 1` knots: `degree + 1` zeros, the uniform interior knots,
/// `degree + 1` ones.
pub fn clamped_uniform(n_ctrl: usize, degree: usize) -> Result<Vec<f64>, KnotError> {
    check_degree(degree)?;
    if n_ctrl < degree + 1 {
        return Err(KnotError::TooFewControlPoints { n_ctrl, degree });
    }
    let n_spans = n_ctrl - degree;
    let mut knots = Vec::with_capacity(n_ctrl + degree + 1);
    knots.extend(std::iter::repeat_n(0.0, degree + 1));
    for i in 1..n_spans {
        knots.push(i as f64 / n_spans as f64);
    }
    knots.extend(std::iter::repeat_n(1.0, degree + 1));
    Ok(knots)
}

/// Validate a knot vector for `n_ctrl` control points of degree `degree`.
pub fn validate(knots: &[f64], n_ctrl: usize, degree: usize) -> Result<(), KnotError> {
    check_degree(degree)?;
    if n_ctrl < degree + 1 {
        return Err(KnotError::TooFewControlPoints { n_ctrl, degree });
    }
    let expected = n_ctrl + degree + 1;
    if knots.len() != expected {
        return Err(KnotError::Length { len: knots.len(), expected });
    }
    for (index, &value) in knots.iter().enumerate() {
        if !value.is_finite() {
            return Err(KnotError::NonFinite { index, value });
        }
        if index > 0 && value < knots[index - 1] {
            return Err(KnotError::Decreasing { index, value, previous: knots[index - 1] });
        }
    }
    let (start, end) = (knots[degree], knots[n_ctrl]);
    if start >= end {
        return Err(KnotError::EmptyDomain { start, end });
    }
    // Interior knots (strictly inside the domain) may repeat at most `degree` times.
    let mut i = degree + 1;
    while i < n_ctrl {
        let value = knots[i];
        let mut j = i;
        while j < n_ctrl && knots[j] == value {
            j += 1;
        }
        if value > start && value < end && j - i > degree {
            return Err(KnotError::Multiplicity { value, multiplicity: j - i, degree });
        }
        i = j;
    }
    Ok(())
}

/// Greville abscissae: the parameter each control point is "attached" to (mean of `degree`
/// consecutive interior knots). Control points placed at `a + (b - a) * greville` make the
/// surface's east/north coordinates exactly affine in (u, v).
pub fn greville(knots: &[f64], degree: usize) -> Vec<f64> {
    let n_ctrl = knots.len() - degree - 1;
    (0..n_ctrl).map(|i| knots[i + 1..=i + degree].iter().sum::<f64>() / degree as f64).collect()
}

/// Number of control points along an axis of length `extent_m` at `cp_per_km` control
/// points per kilometre (paper sec. 4.2), at least `degree + 1`.
pub fn n_ctrl_for_extent(extent_m: f64, cp_per_km: f64, degree: usize) -> Result<usize, KnotError> {
    check_degree(degree)?;
    if !(cp_per_km.is_finite() && cp_per_km > 0.0 && extent_m.is_finite() && extent_m > 0.0) {
        return Err(KnotError::Density { cp_per_km, extent_m });
    }
    let n = (extent_m / 1000.0 * cp_per_km).ceil() as usize;
    Ok(n.max(degree + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamped_uniform_has_expected_shape() {
        let k = clamped_uniform(6, 3).unwrap();
        assert_eq!(k, vec![0.0, 0.0, 0.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0, 1.0, 1.0, 1.0]);
        validate(&k, 6, 3).unwrap();
    }

    #[test]
    fn greville_of_clamped_is_increasing_and_spans_domain() {
        let k = clamped_uniform(9, 3).unwrap();
        let g = greville(&k, 3);
        assert_eq!(g.len(), 9);
        assert_eq!(g[0], 0.0);
        assert!((g[8] - 1.0).abs() < 1e-15);
        assert!(g.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn validation_names_the_problem() {
        assert_eq!(validate(&[0.0; 3], 4, 3), Err(KnotError::Length { len: 3, expected: 8 }));
        let bad = [0.0, 0.0, 0.0, 0.0, 0.6, 0.4, 1.0, 1.0, 1.0, 1.0];
        assert!(matches!(validate(&bad, 6, 3), Err(KnotError::Decreasing { index: 5, .. })));
        assert!(matches!(clamped_uniform(3, 3), Err(KnotError::TooFewControlPoints { .. })));
        assert!(matches!(check_degree(0), Err(KnotError::Degree { degree: 0 })));
        let rep = [0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0];
        assert!(matches!(validate(&rep, 8, 3), Err(KnotError::Multiplicity { .. })));
    }

    #[test]
    fn density_gives_at_least_order() {
        assert_eq!(n_ctrl_for_extent(500.0, 30.0, 3).unwrap(), 15);
        assert_eq!(n_ctrl_for_extent(10.0, 30.0, 3).unwrap(), 4);
        assert!(n_ctrl_for_extent(-1.0, 30.0, 3).is_err());
    }
}
