//! Golden runs: short seeded runs of every algorithm and experiment whose metrics are
//! committed under `tests/golden/` and compared **exactly** in CI.
//!
//! A change that moves a number shows up as a failing test naming the file and the
//! first differing row. When the change is deliberate, regenerate the files with
//! `PROBRL_BLESS=1 cargo test --workspace golden` and say why in the commit.
//!
//! Bit-reproducibility holds within one numeric class of CPUs ([`numeric_class`]):
//! dense layers above `probrl_nn`'s gemm threshold run the `gemm` crate's SIMD
//! kernels, chosen at run time from the CPU's features. Its AVX2+FMA (x86-64-v3) and
//! AVX-512 (x86-64-v4) kernels accumulate every output element over the inner
//! dimension in the same order with fused multiply-adds, so the two levels give the
//! same bits (every golden run blessed on an AVX2 machine matched on an AVX-512 one);
//! older CPUs without FMA round differently. Each golden directory records the class
//! it was blessed on; on another class the comparisons are reported and skipped
//! instead of failing (README, "Reproducibility").

use std::path::{Path, PathBuf};

/// The environment variable that makes [`Golden::check`] write the files instead of
/// comparing.
pub const BLESS: &str = "PROBRL_BLESS";

/// The file in a golden directory that names the instruction-set level.
const PLATFORM: &str = "PLATFORM";

/// The x86-64 micro-architecture level of this CPU as the SIMD kernels see it
/// (`x86-64-v4` with AVX-512F, `x86-64-v3` with AVX2 and FMA, …), or the
/// architecture's name elsewhere.
pub fn isa_level() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86-64-v4".into();
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "x86-64-v3".into();
        }
        if std::arch::is_x86_feature_detected!("sse4.2") {
            return "x86-64-v2".into();
        }
        "x86-64".into()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.into()
    }
}

/// The class of CPUs that give identical results: `x86-64-v3+` for x86-64 with AVX2
/// and FMA (levels v3 and v4), else [`isa_level`].
pub fn numeric_class() -> String {
    match isa_level().as_str() {
        "x86-64-v3" | "x86-64-v4" => "x86-64-v3+".into(),
        other => other.into(),
    }
}

/// A directory of golden files.
#[derive(Clone, Debug)]
pub struct Golden {
    dir: PathBuf,
    bless: bool,
    comparable: bool,
}

/// What [`Golden::check`] found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The output equals the committed file.
    Same,
    /// The file was (re)written.
    Blessed,
    /// Blessed on another instruction-set level; not compared.
    Skipped,
}

impl Golden {
    /// The golden directory `dir` (usually `tests/golden` of the calling crate).
    pub fn new(dir: impl AsRef<Path>) -> Self {
        let dir = dir.as_ref().to_path_buf();
        let bless = std::env::var_os(BLESS).is_some_and(|v| !v.is_empty() && v != "0");
        let recorded = std::fs::read_to_string(dir.join(PLATFORM)).ok();
        let comparable = recorded.as_deref().map(str::trim) == Some(numeric_class().as_str());
        if !bless && !comparable {
            eprintln!(
                "golden runs in {} were blessed on {}, this CPU is {} ({}): comparisons \
                 skipped (results are bit-identical within one numeric class)",
                dir.display(),
                recorded.as_deref().map_or("(no PLATFORM file)", str::trim),
                numeric_class(),
                isa_level()
            );
        }
        Self {
            dir,
            bless,
            comparable,
        }
    }

    /// Compares `actual` with the committed file `name`, or writes it when
    /// `PROBRL_BLESS` is set. Returns a message naming the first differing line when
    /// they differ.
    pub fn check(&self, name: &str, actual: &str) -> Result<Outcome, String> {
        let path = self.dir.join(name);
        if self.bless {
            std::fs::create_dir_all(&self.dir)
                .map_err(|e| format!("{}: {e}", self.dir.display()))?;
            std::fs::write(self.dir.join(PLATFORM), format!("{}\n", numeric_class()))
                .map_err(|e| format!("{}: {e}", self.dir.display()))?;
            std::fs::write(&path, actual).map_err(|e| format!("{}: {e}", path.display()))?;
            return Ok(Outcome::Blessed);
        }
        if !self.comparable {
            return Ok(Outcome::Skipped);
        }
        let expected = std::fs::read_to_string(&path).map_err(|e| {
            format!(
                "{}: {e} (a new golden run: create it with {BLESS}=1)",
                path.display()
            )
        })?;
        if expected == actual {
            return Ok(Outcome::Same);
        }
        let (mut e_lines, mut a_lines) = (expected.lines(), actual.lines());
        let mut line = 1;
        loop {
            match (e_lines.next(), a_lines.next()) {
                (Some(e), Some(a)) if e == a => line += 1,
                (e, a) => {
                    return Err(format!(
                        "{} differs at line {line}:\n  committed: {}\n  now:       {}\n\
                         (if the change is deliberate: {BLESS}=1 cargo test golden, and say why in the commit)",
                        path.display(),
                        e.unwrap_or("(end of file)"),
                        a.unwrap_or("(end of file)")
                    ));
                }
            }
        }
    }

    /// [`Golden::check`] for every `(name, output)`, then one panic listing every
    /// difference (so a blessed change is seen whole).
    pub fn assert_all(&self, cases: &[(String, String)]) {
        let failures: Vec<String> = cases
            .iter()
            .filter_map(|(name, out)| self.check(name, out).err())
            .collect();
        assert!(
            failures.is_empty(),
            "{} of {} golden runs differ:\n{}",
            failures.len(),
            cases.len(),
            failures.join("\n")
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compares_exactly_and_names_the_first_difference() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join(PLATFORM), numeric_class()).unwrap();
        std::fs::write(tmp.path().join("a.csv"), "x,y\n1,2\n3,4\n").unwrap();
        let g = Golden {
            dir: tmp.path().to_path_buf(),
            bless: false,
            comparable: true,
        };
        assert_eq!(g.check("a.csv", "x,y\n1,2\n3,4\n"), Ok(Outcome::Same));
        let e = g.check("a.csv", "x,y\n1,2\n3,5\n").unwrap_err();
        assert!(
            e.contains("line 3") && e.contains("3,4") && e.contains("3,5"),
            "{e}"
        );
        let e = g.check("a.csv", "x,y\n1,2\n").unwrap_err();
        assert!(e.contains("(end of file)"), "{e}");
        assert!(g.check("missing.csv", "").unwrap_err().contains(BLESS));
        let blessing = Golden {
            bless: true,
            ..g.clone()
        };
        assert_eq!(blessing.check("b.csv", "new\n"), Ok(Outcome::Blessed));
        assert_eq!(g.check("b.csv", "new\n"), Ok(Outcome::Same));
        let other = Golden {
            comparable: false,
            ..g
        };
        assert_eq!(other.check("a.csv", "anything"), Ok(Outcome::Skipped));
    }
}
