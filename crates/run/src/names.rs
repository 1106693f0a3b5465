//! "Did you mean …?" for names typed by a user: algorithms, estimators, config keys.

/// The known name closest to `name`: one within a typo or two (optimal string
/// alignment distance ≤ max(1, len/4): `tua` → `tau`) or that `name` starts (`arsm` →
/// `arsm-mc`) first, then by Jaro–Winkler similarity above `threshold`.
pub fn closest<'a>(
    name: &str,
    known: impl IntoIterator<Item = &'a str>,
    threshold: f64,
) -> Option<&'a str> {
    let mut best: Option<(f64, &str)> = None;
    for candidate in known {
        // A name that starts a known one ranks with an exact match: `arsm` means
        // `arsm-mc` before the one-typo `carsm`.
        let prefix = if !name.is_empty() && candidate.starts_with(name) {
            2.0
        } else {
            0.0
        };
        let typos = strsim::osa_distance(name, candidate);
        let close = if typos <= (name.chars().count() / 4).max(1) {
            2.0 - 0.1 * typos as f64
        } else {
            0.0
        };
        let score = close + prefix + strsim::jaro_winkler(name, candidate);
        if score > threshold && best.is_none_or(|(s, _)| score > s) {
            best = Some((score, candidate));
        }
    }
    best.map(|(_, c)| c)
}

/// `"; did you mean `x`?"` for the closest known name, or `""`.
pub fn did_you_mean<'a>(
    name: &str,
    known: impl IntoIterator<Item = &'a str>,
    threshold: f64,
) -> String {
    closest(name, known, threshold).map_or(String::new(), |c| format!("; did you mean `{c}`?"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_first_then_similarity() {
        let known = ["arsm-mc", "ars-mc", "a2c", "carsm"];
        assert_eq!(closest("arsm", known, 0.75), Some("arsm-mc"));
        assert_eq!(closest("carm", known, 0.75), Some("carsm"));
        assert_eq!(closest("a2", known, 0.75), Some("a2c"));
        assert_eq!(closest("zzzz", known, 0.75), None);
        assert_eq!(
            closest("tua", ["gamma", "tau", "train_freq"], 0.8),
            Some("tau")
        );
        assert_eq!(
            did_you_mean("ars-m", known, 0.75),
            "; did you mean `ars-mc`?"
        );
    }
}
