//! The trackers a training run keeps between updates and the means of an algorithm's
//! scalars between metrics rows (both saved in every checkpoint).

use probrl_run::metrics::{GradientVariance, MovingAverage};

use crate::checkpoint::{Checkpointable, State, join};
use crate::error::TrainError;

/// The trackers a training run keeps between updates.
#[derive(Clone, Debug, PartialEq)]
pub struct Trackers {
    /// Evaluation returns, last 100.
    pub eval_returns: MovingAverage,
    /// Policy-gradient variance.
    pub variance: GradientVariance,
}

impl Default for Trackers {
    fn default() -> Self {
        Self {
            eval_returns: MovingAverage::new(100),
            variance: GradientVariance::new(0.99),
        }
    }
}

/// The evaluation returns (`key.eval_returns`) and the gradient variance
/// (`key.variance.…`); the loops keep them under `trackers`.
impl Checkpointable for Trackers {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part(&join(key, "eval_returns"), &mut self.eval_returns)?;
        s.part(&join(key, "variance"), &mut self.variance)
    }
}

/// An algorithm's named scalars (`losses/…`, `charts/…`) and their means between two
/// metrics rows. The names are declared once ([`Scalars::new`], the columns of
/// `metrics.csv`) and every update names each value it adds, so that a value cannot
/// land in another's column.
#[derive(Clone, Debug)]
pub struct Scalars {
    names: &'static [&'static str],
    sums: Vec<f64>,
    count: u64,
}

impl Scalars {
    /// No values yet of the scalars `names`.
    pub fn new(names: &'static [&'static str]) -> Self {
        Self {
            names,
            sums: Vec::new(),
            count: 0,
        }
    }

    /// The scalars' names, in column order.
    pub fn names(&self) -> &'static [&'static str] {
        self.names
    }

    /// Adds one update's values, each with its name, in the declared order.
    ///
    /// # Panics
    /// If the names are not the declared ones in their order (a programming error the
    /// first update of any run shows).
    pub fn add(&mut self, values: &[(&str, f64)]) {
        assert!(
            values.len() == self.names.len()
                && values.iter().zip(self.names).all(|((n, _), m)| n == m),
            "scalars {:?} added where {:?} are declared",
            values.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
            self.names
        );
        if self.sums.len() != values.len() {
            self.sums = vec![0.0; values.len()];
        }
        for (s, (_, v)) in self.sums.iter_mut().zip(values) {
            *s += v;
        }
        self.count += 1;
    }

    /// The means since the last call (NaN for none), then starts again.
    pub fn take(&mut self) -> Vec<f64> {
        let out = if self.count == 0 {
            vec![f64::NAN; self.names.len()]
        } else {
            self.sums.iter().map(|s| s / self.count as f64).collect()
        };
        self.sums.clear();
        self.count = 0;
        out
    }
}

/// The running sums (`key.sums`) and their count (`key.count`): a run stopped between
/// two rows resumes with them.
impl Checkpointable for Scalars {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.f64s(&join(key, "sums"), &mut self.sums)?;
        s.u64(&join(key, "count"), &mut self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalars_average_between_rows_and_survive_a_checkpoint() {
        let mut s = Scalars::new(&["a", "b"]);
        assert!(s.take().iter().all(|v| v.is_nan()));
        s.add(&[("a", 1.0), ("b", 4.0)]);
        s.add(&[("a", 3.0), ("b", 0.0)]);
        let mut ckpt = probrl_run::Checkpoint::default();
        crate::checkpoint::save(&mut s, "s", &mut ckpt).unwrap();
        let mut restored = Scalars::new(&["a", "b"]);
        crate::checkpoint::load(&mut restored, "s", &ckpt).unwrap();
        assert_eq!(s.take(), vec![2.0, 2.0]);
        assert_eq!(restored.take(), vec![2.0, 2.0]);
    }

    #[test]
    #[should_panic(expected = "declared")]
    fn a_value_under_another_name_is_refused() {
        Scalars::new(&["losses/actor", "losses/critic"])
            .add(&[("losses/critic", 1.0), ("losses/actor", 2.0)]);
    }
}
