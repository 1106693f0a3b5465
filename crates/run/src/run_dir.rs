//! A run directory: the resolved config, `metrics.csv` (deterministic: the same seed
//! and config give the same file on any thread count), `timing.csv` (wall-clock),
//! TensorBoard event files, and the latest checkpoint.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::tensorboard::EventWriter;

use crate::error::RunError;

/// File names inside a run directory.
pub const CONFIG: &str = "config.toml";
/// Algorithm, environment and seed of the run.
pub const RUN: &str = "run.json";
/// One row per update.
pub const METRICS: &str = "metrics.csv";
/// Wall-clock time per update (not deterministic, so kept apart from the metrics).
pub const TIMING: &str = "timing.csv";
/// The machine of each session of the run (wall time depends on it, the metrics do
/// not): a row per session from the update it started at ([`RunDir::record_host`]).
pub const HOSTS: &str = "hosts.csv";
/// The latest checkpoint.
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// Folder of the checkpoints kept along training (see [`snapshot_epoch`]).
pub const SNAPSHOTS: &str = "snapshots";

/// Whether a run keeps a copy of its checkpoint after `epoch`: at 1, 2 and 5 times
/// every power of ten (1, 2, 5, 10, 20, 50, 100, …), so that a long run keeps a few
/// dozen megabytes of parameters along training, evenly spaced on a log axis.
pub fn snapshot_epoch(epoch: u64) -> bool {
    let mut e = epoch;
    while e >= 10 && e.is_multiple_of(10) {
        e /= 10;
    }
    matches!(e, 1 | 2 | 5)
}

/// Path of the snapshot of the checkpoint after `epoch` inside the run directory `dir`.
pub fn snapshot_path(dir: &Path, epoch: u64) -> PathBuf {
    dir.join(SNAPSHOTS)
        .join(format!("epoch-{epoch:05}.safetensors"))
}

/// The snapshots in `dir` as (epoch, path), by epoch.
pub fn snapshots(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(dir.join(SNAPSHOTS))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            let epoch = name
                .strip_prefix("epoch-")?
                .strip_suffix(".safetensors")?
                .parse()
                .ok()?;
            Some((epoch, entry.path()))
        })
        .collect();
    found.sort();
    found
}

/// Copies the checkpoint of `dir` to its snapshot for `epoch` (atomically).
pub fn keep_snapshot(dir: &Path, epoch: u64) -> Result<(), RunError> {
    let source = dir.join(CHECKPOINT);
    let data = std::fs::read(&source).map_err(|e| RunError::io(&source, e))?;
    let target = snapshot_path(dir, epoch);
    let folder = dir.join(SNAPSHOTS);
    std::fs::create_dir_all(&folder).map_err(|e| RunError::io(&folder, e))?;
    crate::atomic::write_atomic(&target, &data)
}

/// An open run directory.
pub struct RunDir {
    path: PathBuf,
    metrics: BufWriter<File>,
    timing: BufWriter<File>,
    events: EventWriter<BufWriter<File>>,
}

/// Keeps the header and the first `rows` data rows of a CSV file (a resumed run
/// rewrites the rows after its checkpoint).
fn truncate_rows(path: &Path, rows: u64) -> Result<(), RunError> {
    let file = File::open(path).map_err(|e| RunError::io(path, e))?;
    let mut kept = String::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| RunError::io(path, e))?;
        if i as u64 > rows {
            break;
        }
        kept.push_str(&line);
        kept.push('\n');
    }
    // Atomic: a kill while this runs must not lose rows the checkpoint covers.
    crate::atomic::write_atomic(path, kept.as_bytes())
}

impl RunDir {
    /// Creates `path` for a new run (an error if it already holds one) with the
    /// metrics header `columns`.
    pub fn create(
        path: &Path,
        run_json: &str,
        config_toml: &str,
        columns: &[String],
    ) -> Result<Self, RunError> {
        if path.join(RUN).exists() {
            return Err(RunError::io(
                path,
                "already holds a run; pass --resume to continue it or choose another --out",
            ));
        }
        std::fs::create_dir_all(path).map_err(|e| RunError::io(path, e))?;
        std::fs::write(path.join(CONFIG), config_toml).map_err(|e| RunError::io(path, e))?;
        std::fs::write(path.join(RUN), run_json).map_err(|e| RunError::io(path, e))?;
        std::fs::write(path.join(METRICS), format!("{}\n", columns.join(",")))
            .map_err(|e| RunError::io(path, e))?;
        std::fs::write(path.join(TIMING), "update,wall_secs,steps_per_sec\n")
            .map_err(|e| RunError::io(path, e))?;
        Self::open(path, 0)
    }

    /// Reopens an existing run at the checkpoint after `updates` updates; rows written
    /// after it are dropped.
    pub fn resume(path: &Path, updates: u64) -> Result<Self, RunError> {
        truncate_rows(&path.join(METRICS), updates)?;
        truncate_rows(&path.join(TIMING), updates)?;
        Self::open(path, updates)
    }

    fn open(path: &Path, updates: u64) -> Result<Self, RunError> {
        let append = |name: &str| -> Result<BufWriter<File>, RunError> {
            let p = path.join(name);
            let file = OpenOptions::new()
                .append(true)
                .open(&p)
                .map_err(|e| RunError::io(&p, e))?;
            Ok(BufWriter::new(file))
        };
        // One event file per session; TensorBoard merges a directory's files.
        let events_path = path.join(format!("events.out.tfevents.{updates:09}.probrl"));
        let events_file = File::create(&events_path).map_err(|e| RunError::io(&events_path, e))?;
        let events = EventWriter::new(BufWriter::new(events_file))
            .map_err(|e| RunError::io(&events_path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            metrics: append(METRICS)?,
            timing: append(TIMING)?,
            events,
        })
    }

    /// Records `host` as the machine of the session that starts at its update: rows of
    /// sessions from that update on (a session whose steps are being redone) are
    /// dropped first. Written atomically.
    pub fn record_host(&self, host: &HostRow) -> Result<(), RunError> {
        let mut rows: Vec<HostRow> = read_hosts(&self.path)
            .into_iter()
            .filter(|row| row.from_update < host.from_update)
            .collect();
        rows.push(host.clone());
        write_hosts(&self.path, &rows)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one metrics row, one timing row and the TensorBoard scalars.
    pub fn log(
        &mut self,
        update: u64,
        values: &[f64],
        tags: &[String],
        wall_secs: f64,
        steps_per_sec: f64,
    ) -> Result<(), RunError> {
        let row: Vec<String> = values.iter().map(|v| format_value(*v)).collect();
        let io = |e: std::io::Error| RunError::io(&self.path, e);
        writeln!(self.metrics, "{}", row.join(",")).map_err(io)?;
        writeln!(self.timing, "{update},{wall_secs:.3},{steps_per_sec:.1}").map_err(io)?;
        for (tag, &v) in tags.iter().zip(values) {
            if v.is_finite() {
                self.events
                    .scalar(tag.as_str(), update as i64, v as f32)
                    .map_err(io)?;
            }
        }
        self.events
            .scalar("charts/SPS", update as i64, steps_per_sec as f32)
            .map_err(io)?;
        Ok(())
    }

    /// Adds the animated GIF at `gif` (an evaluation video) to the TensorBoard events
    /// as image `videos/eval` at `update`.
    pub fn log_video(&mut self, update: u64, gif: &Path) -> Result<(), RunError> {
        let bytes = std::fs::read(gif).map_err(|e| RunError::io(gif, e))?;
        // The GIF header: "GIF89a", then the width and height (little-endian u16).
        if bytes.len() < 10 || !bytes.starts_with(b"GIF8") {
            return Err(RunError::corrupt(gif, "not a GIF"));
        }
        let size = (
            usize::from(u16::from_le_bytes([bytes[6], bytes[7]])),
            usize::from(u16::from_le_bytes([bytes[8], bytes[9]])),
        );
        self.events
            .image("videos/eval", update as i64, size, &bytes)
            .map_err(|e| RunError::io(&self.path, e))
    }

    /// Flushes every file (before a checkpoint, so the rows it covers are on disk).
    pub fn flush(&mut self) -> Result<(), RunError> {
        let path = self.path.clone();
        let io = |e: std::io::Error| RunError::io(&path, e);
        self.metrics.flush().map_err(io)?;
        self.timing.flush().map_err(io)?;
        Ok(())
    }
}

/// [`HOSTS`]' header.
const HOSTS_HEADER: &str = "from_update,cpu,simd,threads,build";

/// One session's machine: a row of a run's [`HOSTS`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostRow {
    /// The update the session started from (0 for the first).
    pub from_update: u64,
    /// The CPU's model name (`/proc/cpuinfo`; the architecture where it cannot be read).
    pub cpu: String,
    /// The instruction-set level probrl's kernels ran at (`probrl_nn::simd::level`).
    pub simd: String,
    /// Threads of the session's thread pool.
    pub threads: usize,
    /// `release` or `debug` (an unoptimised build runs several times slower).
    pub build: String,
}

impl HostRow {
    /// This machine and build, for a session starting at `from_update` with kernels
    /// at level `simd` on `threads` threads.
    pub fn here(from_update: u64, simd: &str, threads: usize) -> Self {
        Self {
            from_update,
            cpu: cpu_model(),
            simd: simd.to_string(),
            threads,
            build: if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            }
            .to_string(),
        }
    }

    /// The machine in words: "AMD EPYC, avx512, 2 threads, release".
    pub fn machine(&self) -> String {
        format!(
            "{}, {}, {} thread{}, {}",
            self.cpu,
            self.simd,
            self.threads,
            if self.threads == 1 { "" } else { "s" },
            self.build
        )
    }
}

/// The CPU's model name as `/proc/cpuinfo` gives it (commas dropped, for CSV), or the
/// architecture's name where there is none.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
                .map(|(_, name)| name.replace(',', " ").trim().to_string())
        })
        .filter(|name| !name.is_empty())
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Writes `rows` as `dir`'s [`HOSTS`], atomically (commas in a CPU name become spaces,
/// so that [`read_hosts`] reads back what was written).
pub fn write_hosts(dir: &Path, rows: &[HostRow]) -> Result<(), RunError> {
    let mut text = format!("{HOSTS_HEADER}\n");
    for row in rows {
        text.push_str(&format!(
            "{},{},{},{},{}\n",
            row.from_update,
            row.cpu.replace(',', " "),
            row.simd,
            row.threads,
            row.build
        ));
    }
    crate::atomic::write_atomic(&dir.join(HOSTS), text.as_bytes())
}

/// The rows of `dir`'s [`HOSTS`] (empty where a run has none: runs made before it
/// existed); a row that does not parse is skipped.
pub fn read_hosts(dir: &Path) -> Vec<HostRow> {
    let Ok(text) = std::fs::read_to_string(dir.join(HOSTS)) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let [from, cpu, simd, threads, build] = cells[..] else {
                return None;
            };
            Some(HostRow {
                from_update: from.trim().parse().ok()?,
                cpu: cpu.to_string(),
                simd: simd.to_string(),
                threads: threads.trim().parse().ok()?,
                build: build.to_string(),
            })
        })
        .collect()
}

/// One row of a run's `timing.csv`, as [`read_timing`] reads it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimingRow {
    /// The update (metrics row) the time was taken at; `None` where the cell is not a count.
    pub update: Option<u64>,
    /// Wall seconds since the run began, summed over its sessions; NaN where unreadable.
    pub wall_secs: f64,
    /// Environment steps (or items) per second over the row's own stretch; NaN where
    /// unreadable.
    pub steps_per_sec: f64,
}

/// The rows of the run directory `dir`'s `timing.csv`, one per line, with columns found
/// by their header names. A session whose clock restarted at zero (a trainer that does
/// not carry its wall time through a checkpoint) continues from the last session's
/// time, so `wall_secs` never runs backwards; a row earlier than the one before it marks
/// such a restart. Empty where the run has no timing file or its header lacks
/// `wall_secs`; a cell that does not parse reads as NaN (`None`) and keeps its row, so
/// the rows stay aligned with `metrics.csv`'s.
pub fn read_timing(dir: &Path) -> Vec<TimingRow> {
    let Ok(text) = std::fs::read_to_string(dir.join(TIMING)) else {
        return Vec::new();
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|c| c.trim() == name);
    let (update, wall, rate) = (
        column("update"),
        column("wall_secs"),
        column("steps_per_sec"),
    );
    let Some(wall) = wall else {
        return Vec::new();
    };
    let (mut offset, mut previous) = (0.0, 0.0);
    lines
        .filter(|line| !line.trim().is_empty())
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let number = |at: Option<usize>| {
                at.and_then(|i| cells.get(i)?.trim().parse::<f64>().ok())
                    .unwrap_or(f64::NAN)
            };
            let secs = number(Some(wall));
            if secs < previous {
                offset += previous;
            }
            if secs.is_finite() {
                previous = secs;
            }
            TimingRow {
                update: update.and_then(|i| cells.get(i)?.trim().parse().ok()),
                wall_secs: offset + secs,
                steps_per_sec: number(rate),
            }
        })
        .collect()
}

/// A CSV cell: integers without a decimal point, floats in shortest round-trip form,
/// NaN as an empty cell.
fn format_value(v: f64) -> String {
    if v.is_nan() {
        String::new()
    } else if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_keep_one_row_per_session_and_a_resume_replaces_the_redone_ones() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("run");
        let dir = RunDir::create(&path, "{}", "", &["a".to_string()]).unwrap();
        assert!(
            read_hosts(&path).is_empty(),
            "none before a session records one"
        );
        let first = HostRow {
            cpu: "Some, CPU".into(),
            ..HostRow::here(0, "avx2", 2)
        };
        dir.record_host(&first).unwrap();
        dir.record_host(&HostRow::here(40, "avx512", 1)).unwrap();
        // A session killed before its checkpoint: the next resumes from update 40 again.
        dir.record_host(&HostRow::here(40, "avx2", 2)).unwrap();
        let rows = read_hosts(&path);
        assert_eq!(rows.len(), 2, "{rows:?}");
        assert_eq!(rows[0].cpu, "Some  CPU", "a comma would split the cell");
        assert_eq!((rows[1].from_update, rows[1].simd.as_str()), (40, "avx2"));
        assert_eq!(
            rows[1].build,
            if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            }
        );
        assert_eq!(rows[1].threads, 2);
        assert!(rows[1].machine().ends_with(", avx2, 2 threads, debug") || !cfg!(debug_assertions));
        assert!(!cpu_model().is_empty() && !cpu_model().contains(','));
    }

    #[test]
    fn snapshots_at_one_two_five_per_decade() {
        let kept: Vec<u64> = (1..=1000).filter(|&e| snapshot_epoch(e)).collect();
        assert_eq!(
            kept,
            [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000],
            "epochs kept"
        );
        assert!(!snapshot_epoch(0));
    }

    #[test]
    fn snapshots_are_listed_by_epoch() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join(CHECKPOINT), b"params").unwrap();
        for epoch in [20, 2, 5] {
            keep_snapshot(tmp.path(), epoch).unwrap();
        }
        std::fs::write(tmp.path().join(SNAPSHOTS).join("notes.txt"), b"x").unwrap();
        let found: Vec<u64> = snapshots(tmp.path()).into_iter().map(|(e, _)| e).collect();
        assert_eq!(found, [2, 5, 20]);
        assert_eq!(
            std::fs::read(snapshot_path(tmp.path(), 5)).unwrap(),
            b"params"
        );
    }

    #[test]
    fn timing_continues_the_clock_of_a_restarted_session_and_keeps_bad_rows() {
        let tmp = tempfile::tempdir().unwrap();
        assert!(read_timing(tmp.path()).is_empty(), "no file, no rows");
        std::fs::write(
            tmp.path().join(TIMING),
            "update,wall_secs,steps_per_sec\n1,10.0,5.0\n2,20.0,4.0\n3,x,\n4,3.0,6.0\n5,8.0,7.5\n",
        )
        .unwrap();
        let rows = read_timing(tmp.path());
        let walls: Vec<f64> = rows.iter().map(|r| r.wall_secs).collect();
        assert_eq!(walls[..2], [10.0, 20.0]);
        assert!(walls[2].is_nan(), "an unreadable row stays, as NaN");
        // The fourth row's clock restarted: it continues from the second row's 20 s.
        assert_eq!(walls[3..], [23.0, 28.0]);
        let updates: Vec<Option<u64>> = rows.iter().map(|r| r.update).collect();
        assert_eq!(updates, [Some(1), Some(2), Some(3), Some(4), Some(5)]);
        assert_eq!(rows[4].steps_per_sec, 7.5);
        assert!(rows[2].steps_per_sec.is_nan());
        // Columns are found by name, not by place.
        std::fs::write(
            tmp.path().join(TIMING),
            "steps_per_sec,update,wall_secs\n2.5,7,1.5\n",
        )
        .unwrap();
        assert_eq!(
            read_timing(tmp.path()),
            [TimingRow {
                update: Some(7),
                wall_secs: 1.5,
                steps_per_sec: 2.5
            }]
        );
    }
}
