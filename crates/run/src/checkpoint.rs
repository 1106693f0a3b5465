//! Training checkpoints: named `f32`/`f64` vectors and integer counters in one
//! safetensors file, written atomically (temporary file, fsync, rename).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::error::RunError;

/// The complete state of a run at an update boundary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    f32s: BTreeMap<String, Vec<f32>>,
    f64s: BTreeMap<String, Vec<f64>>,
    meta: BTreeMap<String, String>,
}

fn missing(name: &str) -> RunError {
    RunError::Checkpoint(format!("no entry `{name}`"))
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
    pub fn tensor(&self, name: &str) -> Result<&[f32], RunError> {
        self.f32s
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| missing(name))
    }

    /// An `f64` vector.
    pub fn f64s(&self, name: &str) -> Result<&[f64], RunError> {
        self.f64s
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| missing(name))
    }

    /// An integer.
    pub fn u64(&self, name: &str) -> Result<u64, RunError> {
        self.meta
            .get(name)
            .ok_or_else(|| missing(name))?
            .parse()
            .map_err(|_| RunError::Checkpoint(format!("entry `{name}` is not an integer")))
    }

    /// A string.
    pub fn str(&self, name: &str) -> Result<&str, RunError> {
        self.meta
            .get(name)
            .map(String::as_str)
            .ok_or_else(|| missing(name))
    }

    /// Writes the checkpoint to `path` atomically: a crash leaves either the old file
    /// or the new one, never a torn one.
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
        let meta: HashMap<String, String> = self.meta.clone().into_iter().collect();
        let data =
            safetensors::tensor::serialize(views, Some(meta)).map_err(|e| RunError::io(path, e))?;
        crate::atomic::write_atomic(path, &data)
    }

    /// Reads a checkpoint written by [`Checkpoint::save_atomic`].
    pub fn load(path: &Path) -> Result<Self, RunError> {
        let data = std::fs::read(path).map_err(|e| RunError::io(path, e))?;
        let tensors = SafeTensors::deserialize(&data).map_err(|e| RunError::io(path, e))?;
        let (_, metadata) = SafeTensors::read_metadata(&data).map_err(|e| RunError::io(path, e))?;
        let mut ckpt = Checkpoint {
            meta: metadata
                .metadata()
                .clone()
                .unwrap_or_default()
                .into_iter()
                .collect(),
            ..Default::default()
        };
        for (name, view) in tensors.tensors() {
            match view.dtype() {
                Dtype::F32 => {
                    let v = view
                        .data()
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
                        .collect();
                    ckpt.f32s.insert(name, v);
                }
                Dtype::F64 => {
                    let v = view
                        .data()
                        .chunks_exact(8)
                        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                        .collect();
                    ckpt.f64s.insert(name, v);
                }
                other => {
                    return Err(RunError::io(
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
}
