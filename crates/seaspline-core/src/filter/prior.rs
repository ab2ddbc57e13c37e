//! The filter's prior (paper sec. 3.2): the mean is the initial surface with zero bias; the
//! covariance correlates nearby control points with a squared-exponential kernel over their
//! index distance, per coordinate, and keeps the bias independent.

use super::FilterConfig;
use crate::spline::SplineSurface;

/// Prior covariance of the paper's state: per coordinate a squared-exponential kernel over
/// control-point index distance (`corr` spacings; 0 = diagonal), and sigma_bias^2 I for B.
pub fn prior_covariance(nu: usize, nv: usize, config: &FilterConfig) -> Vec<f64> {
    let n_cp = nu * nv;
    let n = 3 * n_cp + 3;
    let mut cov = vec![0.0; n * n];
    // A correlation length whose square underflows is a diagonal prior (0 / 0 is NaN).
    let corr2 = config.prior_correlation_spacings * config.prior_correlation_spacings;
    let sig = [config.sigma_xy_m, config.sigma_xy_m, config.sigma_z_m];
    for (d, s) in sig.iter().enumerate() {
        let var = s * s;
        if var == 0.0 {
            continue;
        }
        for k in 0..n_cp {
            let (i, j) = ((k % nu) as f64, (k / nu) as f64);
            for k2 in 0..n_cp {
                let rho = if corr2 > 0.0 {
                    let (i2, j2) = ((k2 % nu) as f64, (k2 / nu) as f64);
                    let r2 = ((i - i2).powi(2) + (j - j2).powi(2)) / corr2;
                    if r2 > 60.0 {
                        0.0
                    } else {
                        (-0.5 * r2).exp()
                    }
                } else if k == k2 {
                    1.0
                } else {
                    0.0
                };
                cov[(d * n_cp + k) * n + d * n_cp + k2] = var * rho;
            }
        }
    }
    for d in 0..3 {
        let b = 3 * n_cp + d;
        cov[b * n + b] = config.sigma_bias_m * config.sigma_bias_m;
    }
    cov
}

/// Prior mean of the state: the surface's control points as P, bias zero.
pub fn prior_state(surface: &SplineSurface) -> Vec<f64> {
    let n_cp = surface.nu() * surface.nv();
    let mut x = vec![0.0; 3 * n_cp + 3];
    for (k, c) in surface.control_points().iter().enumerate() {
        for d in 0..3 {
            x[d * n_cp + k] = c[d];
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_correlation_length_whose_square_underflows_is_a_diagonal_prior() {
        let tiny = FilterConfig { prior_correlation_spacings: 1e-200, ..Default::default() };
        let diagonal = FilterConfig { prior_correlation_spacings: 0.0, ..Default::default() };
        assert_eq!(prior_covariance(4, 3, &tiny), prior_covariance(4, 3, &diagonal));
    }
}
