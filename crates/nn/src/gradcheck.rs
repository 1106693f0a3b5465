//! Finite-difference checks of hand-written derivatives — the one helper every
//! gradient test in the workspace uses: the central difference of a loss along one
//! coordinate, and the tolerance it is compared with.

/// (f(h) − f(−h)) / 2h, where `f(δ)` is the loss with one coordinate moved by δ.
pub fn central_difference(mut f: impl FnMut(f64) -> f64, h: f64) -> f64 {
    (f(h) - f(-h)) / (2.0 * h)
}

/// Whether `analytic` agrees with `numeric` to within `relative`·max(|numeric|,
/// |analytic|) + `absolute`.
pub fn agrees(numeric: f64, analytic: f64, relative: f64, absolute: f64) -> bool {
    (numeric - analytic).abs() <= relative * numeric.abs().max(analytic.abs()) + absolute
}

/// Panics, naming `what` and both values, unless [`agrees`] holds.
#[track_caller]
pub fn assert_agrees(what: &str, numeric: f64, analytic: f64, relative: f64, absolute: f64) {
    assert!(
        agrees(numeric, analytic, relative, absolute),
        "{what}: finite difference {numeric}, analytic {analytic}"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_central_difference_of_a_cubic_is_its_derivative_to_second_order() {
        let x0 = 0.7f64;
        let fd = central_difference(|d| (x0 + d).powi(3), 1e-4);
        assert!((fd - 3.0 * x0 * x0).abs() < 1e-7);
        assert!(agrees(fd, 3.0 * x0 * x0, 1e-6, 0.0));
        // A wrong derivative (a 10% error) is refused.
        assert!(!agrees(fd, 1.1 * 3.0 * x0 * x0, 2e-2, 1e-4));
    }

    #[test]
    #[should_panic(expected = "w[3]: finite difference")]
    fn a_disagreement_names_the_coordinate() {
        assert_agrees("w[3]", 1.0, 2.0, 1e-2, 1e-4);
    }
}
