//! Training checkpoints: named `f32`/`f64` vectors and integer counters in one
//! safetensors file, written atomically (temporary file, fsync, rename).
//!
//! Every tensor and the metadata carry a CRC32C (as TensorFlow's tensor bundles keep
//! one per tensor), checked on load: flipped bytes or a truncated file are an error,
//! never weights resumed silently. Each save keeps the checkpoint it replaces as
//! [`previous_path`], and [`Checkpoint::load_latest`] falls back to that one, with a
//! warning, when the newest is missing, truncated or fails its checksums. Checkpoints
//! written before the checksums existed load unverified.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::error::{CheckpointError, RunError};

/// The complete state of a run at an update boundary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    f32s: BTreeMap<String, Vec<f32>>,
    f64s: BTreeMap<String, Vec<f64>>,
    meta: BTreeMap<String, String>,
}

fn missing(name: &str) -> CheckpointError {
    CheckpointError::Missing { key: name.into() }
}

/// Metadata keys that hold checksums: `crc32c` for the metadata, `crc32c/NAME` for
/// tensor NAME (names of the caller's entries must not start with `crc32c`).
const CRC: &str = "crc32c";

/// The CRC32C of the metadata: each key and value followed by a zero byte, in key
/// order.
fn metadata_crc(meta: &BTreeMap<String, String>) -> u32 {
    let mut crc = 0;
    for (key, value) in meta {
        for bytes in [key.as_bytes(), &[0], value.as_bytes(), &[0]] {
            crc = crc32c::crc32c_append(crc, bytes);
        }
    }
    crc
}

/// Where a save keeps the checkpoint that `path` held before: `NAME.prev.EXT` beside
/// it (`checkpoint.prev.safetensors`).
pub fn previous_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let name = match path.extension() {
        Some(ext) => format!("{stem}.prev.{}", ext.to_string_lossy()),
        None => format!("{stem}.prev"),
    };
    path.with_file_name(name)
}

impl Checkpoint {
    /// Stores an `f32` vector.
    pub fn put_tensor(&mut self, name: &str, values: &[f32]) {
        self.f32s.insert(name.to_string(), values.to_vec());
    }

    /// Stores an `f64` vector.
    pub fn put_f64s(&mut self, name: &str, values: &[f64]) {
        self.f64s.insert(name.to_string(), values.to_vec());
    }

    /// Stores an integer.
    pub fn put_u64(&mut self, name: &str, value: u64) {
        self.meta.insert(name.to_string(), value.to_string());
    }

    /// Stores a string.
    pub fn put_str(&mut self, name: &str, value: &str) {
        self.meta.insert(name.to_string(), value.to_string());
    }

    /// An `f32` vector.
    pub fn tensor(&self, name: &str) -> Result<&[f32], CheckpointError> {
        self.f32s
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| missing(name))
    }

    /// An `f64` vector.
    pub fn f64s(&self, name: &str) -> Result<&[f64], CheckpointError> {
        self.f64s
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| missing(name))
    }

    /// An integer.
    pub fn u64(&self, name: &str) -> Result<u64, CheckpointError> {
        self.meta
            .get(name)
            .ok_or_else(|| missing(name))?
            .parse()
            .map_err(|_| CheckpointError::WrongKind {
                key: name.into(),
                expected: "an integer",
            })
    }

    /// A string.
    pub fn str(&self, name: &str) -> Result<&str, CheckpointError> {
        self.meta
            .get(name)
            .map(String::as_str)
            .ok_or_else(|| missing(name))
    }

    /// Writes the checkpoint to `path` atomically with its checksums: a crash leaves
    /// either the old file or the new one, never a torn one. The file `path` held moves
    /// to [`previous_path`].
    pub fn save_atomic(&self, path: &Path) -> Result<(), RunError> {
        let bytes_f32: Vec<(String, Vec<u8>)> = self
            .f32s
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
            .collect();
        let bytes_f64: Vec<(String, Vec<u8>)> = self
            .f64s
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
            .collect();
        let mut views = Vec::new();
        for ((name, bytes), dtype) in bytes_f32
            .iter()
            .map(|e| (e, Dtype::F32))
            .chain(bytes_f64.iter().map(|e| (e, Dtype::F64)))
        {
            let n = bytes.len() * 8 / dtype.bitsize();
            let view = TensorView::new(dtype, vec![n], bytes)
                .map_err(|e| RunError::io(path, format!("{name}: {e}")))?;
            views.push((name.clone(), view));
        }
        let mut meta: HashMap<String, String> = self.meta.clone().into_iter().collect();
        debug_assert!(meta.keys().all(|k| !k.starts_with(CRC)), "reserved key");
        meta.insert(CRC.into(), format!("{:08x}", metadata_crc(&self.meta)));
        for (name, view) in &views {
            let crc = crc32c::crc32c(view.data());
            meta.insert(format!("{CRC}/{name}"), format!("{crc:08x}"));
        }
        let data =
            safetensors::tensor::serialize(views, Some(meta)).map_err(|e| RunError::io(path, e))?;
        crate::atomic::write_atomic_keeping_previous(path, &data, &previous_path(path))
    }

    /// Whether `path` or its [`previous_path`] holds a checkpoint file.
    pub fn exists(path: &Path) -> bool {
        path.exists() || previous_path(path).exists()
    }

    /// The checkpoint at `path`, or, when that one is missing, truncated or corrupt,
    /// the previous one ([`previous_path`]) with a warning that names what was skipped
    /// and why. An error when neither loads.
    pub fn load_latest(path: &Path) -> Result<(Self, Option<String>), RunError> {
        let newest = match Self::load(path) {
            Ok(ckpt) => return Ok((ckpt, None)),
            Err(e) => e,
        };
        let previous = previous_path(path);
        if !previous.exists() {
            return Err(newest);
        }
        match Self::load(&previous) {
            Ok(ckpt) => Ok((
                ckpt,
                Some(format!(
                    "skipped the newest checkpoint ({newest}); continuing from the previous one, {}",
                    previous.display()
                )),
            )),
            Err(e) => Err(RunError::corrupt(
                path,
                format!(
                    "the newest checkpoint failed ({newest}) and so did the previous one ({e})"
                ),
            )),
        }
    }

    /// Reads a checkpoint written by [`Checkpoint::save_atomic`] and verifies its
    /// checksums ([`RunError::Corrupt`] when a byte differs or the file is cut short).
    pub fn load(path: &Path) -> Result<Self, RunError> {
        let data = std::fs::read(path).map_err(|e| RunError::io(path, e))?;
        let tensors = SafeTensors::deserialize(&data).map_err(|e| RunError::corrupt(path, e))?;
        let (_, metadata) =
            SafeTensors::read_metadata(&data).map_err(|e| RunError::corrupt(path, e))?;
        let (crcs, meta): (BTreeMap<String, String>, BTreeMap<String, String>) = metadata
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .partition(|(key, _)| key.starts_with(CRC));
        let verified = !crcs.is_empty();
        let expect = |key: &str, actual: u32, what: &str| -> Result<(), RunError> {
            match crcs.get(key) {
                Some(stored) if u32::from_str_radix(stored, 16).ok() == Some(actual) => Ok(()),
                Some(stored) => Err(RunError::corrupt(
                    path,
                    format!("{what} has CRC32C {actual:08x}, {stored} was written"),
                )),
                None => Err(RunError::corrupt(path, format!("{what} has no checksum"))),
            }
        };
        if verified {
            expect(CRC, metadata_crc(&meta), "the metadata")?;
            if crcs.len() != tensors.len() + 1 {
                return Err(RunError::corrupt(
                    path,
                    format!("{} tensors but {} checksums", tensors.len(), crcs.len() - 1),
                ));
            }
        }
        let mut ckpt = Checkpoint {
            meta,
            ..Default::default()
        };
        for (name, view) in tensors.tensors() {
            if verified {
                let key = format!("{CRC}/{name}");
                expect(
                    &key,
                    crc32c::crc32c(view.data()),
                    &format!("tensor `{name}`"),
                )?;
            }
            match view.dtype() {
                Dtype::F32 => {
                    let v = view
                        .data()
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect();
                    ckpt.f32s.insert(name, v);
                }
                Dtype::F64 => {
                    let v = view
                        .data()
                        .chunks_exact(8)
                        .map(|b| {
                            f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
                        })
                        .collect();
                    ckpt.f64s.insert(name, v);
                }
                other => {
                    return Err(RunError::corrupt(
                        path,
                        format!("tensor `{name}` has dtype {other:?}, not F32/F64"),
                    ));
                }
            }
        }
        Ok(ckpt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.safetensors");
        let mut c = Checkpoint::default();
        c.put_tensor("a", &[1.0, -2.5, f32::MIN_POSITIVE]);
        c.put_f64s("b", &[0.1, 1e300]);
        c.put_u64("n", u64::MAX);
        c.put_str("s", "x");
        c.put_tensor("empty", &[]);
        c.save_atomic(&path).unwrap();
        assert_eq!(Checkpoint::load(&path).unwrap(), c);
        assert!(Checkpoint::load(&dir.path().join("missing")).is_err());
        std::fs::write(&path, b"garbage").unwrap();
        assert!(Checkpoint::load(&path).is_err());
    }

    fn sample(step: u64) -> Checkpoint {
        let mut c = Checkpoint::default();
        c.put_tensor(
            "weights",
            &(0..4096).map(|i| i as f32 * 0.25).collect::<Vec<_>>(),
        );
        c.put_f64s("moments", &[0.5, 1.5, step as f64]);
        c.put_u64("run.rows", step);
        c
    }

    #[test]
    fn flipped_bytes_anywhere_are_detected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.safetensors");
        sample(3).save_atomic(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        // Every byte of the tensor data, and a sample of the header, flipped one at a
        // time: each must fail to load (an error, not a checkpoint with other values).
        let header = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize + 8;
        let mut flipped = 0;
        for at in (8..header).step_by(7).chain(header..bytes.len()) {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            std::fs::write(&path, &bad).unwrap();
            match Checkpoint::load(&path) {
                Err(_) => flipped += 1,
                // A flip inside the JSON header's padding or whitespace changes nothing.
                Ok(c) => assert_eq!(c, sample(3), "byte {at} flipped into other values"),
            }
        }
        assert!(
            flipped > bytes.len() - header,
            "{flipped} of {} flips detected",
            bytes.len()
        );
        let mut bad = bytes.clone();
        bad[header + 100] ^= 1;
        std::fs::write(&path, &bad).unwrap();
        let error = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(
            error.contains("corrupt checkpoint") && error.contains("CRC32C"),
            "{error}"
        );
    }

    #[test]
    fn a_corrupt_or_truncated_newest_falls_back_to_the_previous() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint.safetensors");
        assert_eq!(
            previous_path(&path),
            dir.path().join("checkpoint.prev.safetensors")
        );
        sample(1).save_atomic(&path).unwrap();
        assert!(!previous_path(&path).exists());
        sample(2).save_atomic(&path).unwrap();
        let (c, warning) = Checkpoint::load_latest(&path).unwrap();
        assert_eq!((c, warning), (sample(2), None));
        let good = std::fs::read(&path).unwrap();
        for damaged in [good[..good.len() / 2].to_vec(), {
            let mut b = good.clone();
            let n = b.len();
            b[n - 64..].iter_mut().for_each(|x| *x = !*x);
            b
        }] {
            std::fs::write(&path, &damaged).unwrap();
            let (c, warning) = Checkpoint::load_latest(&path).unwrap();
            assert_eq!(c, sample(1));
            let warning = warning.unwrap();
            assert!(warning.contains("checkpoint.prev.safetensors"), "{warning}");
        }
        // The newest missing (a crash between the renames): the previous one.
        std::fs::remove_file(&path).unwrap();
        assert!(Checkpoint::exists(&path));
        assert_eq!(Checkpoint::load_latest(&path).unwrap().0, sample(1));
        // Both damaged: an error that names both.
        std::fs::write(&path, b"x").unwrap();
        std::fs::write(previous_path(&path), b"y").unwrap();
        let error = Checkpoint::load_latest(&path).unwrap_err().to_string();
        assert!(error.contains("previous one"), "{error}");
    }

    #[test]
    fn checkpoints_without_checksums_still_load() {
        // Written as before checksums existed: safetensors with plain metadata.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.safetensors");
        let bytes: Vec<u8> = [1.0f32, 2.0].iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = TensorView::new(Dtype::F32, vec![2], &bytes).unwrap();
        let meta = HashMap::from([("run.rows".to_string(), "7".to_string())]);
        let data = safetensors::tensor::serialize([("w", view)], Some(meta)).unwrap();
        std::fs::write(&path, data).unwrap();
        let c = Checkpoint::load(&path).unwrap();
        assert_eq!(c.tensor("w").unwrap(), &[1.0, 2.0]);
        assert_eq!(c.u64("run.rows").unwrap(), 7);
    }
}
