//! MNIST from the four standard idx files (gzipped or not), binarised and split as the
//! ARSM authors' code does: their `input_data.read_data_sets` (TensorFlow 1) keeps the
//! **first** 5,000 images of the training file for validation and the other 55,000 for
//! training; the 10,000 test images are the test set.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::ExperimentError;

/// Pixels per image (28 × 28).
pub const PIXELS: usize = 784;
/// Images of the training file kept for validation (the first ones).
pub const VALID: usize = 5_000;

/// One split: binarised images (`len × 784`, values 0 or 1) and labels.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Binarised pixels, row-major.
    pub images: Vec<u8>,
    /// Digit labels 0–9.
    pub labels: Vec<u8>,
}

impl Split {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether the split is empty.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Image `i` (784 values).
    pub fn image(&self, i: usize) -> &[u8] {
        &self.images[i * PIXELS..(i + 1) * PIXELS]
    }
}

/// Binarised MNIST in the dissertation's 55k / 5k / 10k split.
#[derive(Clone, Debug, PartialEq)]
pub struct Mnist {
    /// The last 55,000 images of the training file.
    pub train: Split,
    /// The first 5,000 images of the training file.
    pub valid: Split,
    /// The 10,000 test images.
    pub test: Split,
}

fn bad(path: &Path, message: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Config(format!("{}: {message}", path.display()))
}

/// The data directory: `flag` if given, else `PROBRL_DATA_DIR`, else an error that
/// says how to get the files.
pub fn data_dir(flag: Option<&Path>) -> Result<PathBuf, ExperimentError> {
    match flag {
        Some(p) => Ok(p.to_path_buf()),
        None => std::env::var_os("PROBRL_DATA_DIR")
            .map(PathBuf::from)
            .ok_or_else(|| {
                ExperimentError::Config(
                "no MNIST directory: pass --data-dir DIR or set PROBRL_DATA_DIR to a directory \
                 holding train-images-idx3-ubyte(.gz), train-labels-idx1-ubyte(.gz), \
                 t10k-images-idx3-ubyte(.gz) and t10k-labels-idx1-ubyte(.gz)"
                    .into(),
            )
            }),
    }
}

/// Reads `dir/name`, or `dir/name.gz` decompressed.
fn read_file(dir: &Path, name: &str) -> Result<(PathBuf, Vec<u8>), ExperimentError> {
    let plain = dir.join(name);
    let gz = dir.join(format!("{name}.gz"));
    let io = |path: &Path, source| ExperimentError::Io {
        path: path.display().to_string(),
        source,
    };
    if plain.exists() {
        let bytes = std::fs::read(&plain).map_err(|e| io(&plain, e))?;
        Ok((plain, bytes))
    } else if gz.exists() {
        let file = std::fs::File::open(&gz).map_err(|e| io(&gz, e))?;
        let mut bytes = Vec::new();
        flate2::read::GzDecoder::new(file)
            .read_to_end(&mut bytes)
            .map_err(|e| bad(&gz, format!("not a valid gzip file ({e})")))?;
        Ok((gz, bytes))
    } else {
        Err(bad(&plain, "missing (neither it nor its .gz exists)"))
    }
}

/// Parses an idx file with the given magic number and dimensions; returns the payload.
fn parse_idx<'a>(
    path: &Path,
    bytes: &'a [u8],
    magic: u32,
    dims: &[usize],
) -> Result<&'a [u8], ExperimentError> {
    let header = 4 + 4 * dims.len();
    if bytes.len() < header {
        return Err(bad(path, "truncated idx header"));
    }
    let word = |i: usize| u32::from_be_bytes(bytes[4 * i..4 * i + 4].try_into().expect("4 bytes"));
    if word(0) != magic {
        return Err(bad(
            path,
            format!("magic number {:#010x}, expected {magic:#010x}", word(0)),
        ));
    }
    for (k, &d) in dims.iter().enumerate() {
        if word(k + 1) as usize != d {
            return Err(bad(
                path,
                format!("dimension {k} is {}, expected {d}", word(k + 1)),
            ));
        }
    }
    let payload: usize = dims.iter().product();
    if bytes.len() != header + payload {
        return Err(bad(
            path,
            format!(
                "{} bytes of data, expected {payload} (truncated or padded)",
                bytes.len() - header
            ),
        ));
    }
    Ok(&bytes[header..])
}

fn load_pair(dir: &Path, prefix: &str, n: usize) -> Result<Split, ExperimentError> {
    let (image_path, image_bytes) = read_file(dir, &format!("{prefix}-images-idx3-ubyte"))?;
    let (label_path, label_bytes) = read_file(dir, &format!("{prefix}-labels-idx1-ubyte"))?;
    let pixels = parse_idx(&image_path, &image_bytes, 0x0000_0803, &[n, 28, 28])?;
    let labels = parse_idx(&label_path, &label_bytes, 0x0000_0801, &[n])?;
    if let Some(l) = labels.iter().find(|&&l| l > 9) {
        return Err(bad(&label_path, format!("label {l} is not a digit")));
    }
    Ok(Split {
        // Binarise: pixel / 255 > 0.5.
        images: pixels
            .iter()
            .map(|&p| u8::from(p as f64 / 255.0 > 0.5))
            .collect(),
        labels: labels.to_vec(),
    })
}

/// Loads and splits MNIST from `dir`.
pub fn load(dir: &Path) -> Result<Mnist, ExperimentError> {
    let mut valid = load_pair(dir, "train", 60_000)?;
    let train = Split {
        images: valid.images.split_off(VALID * PIXELS),
        labels: valid.labels.split_off(VALID),
    };
    let test = load_pair(dir, "t10k", 10_000)?;
    Ok(Mnist { train, valid, test })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// `PROBRL_DATA_DIR`, else the workplace's `shared/data/mnist` beside the project.
    pub(crate) fn shared() -> PathBuf {
        std::env::var_os("PROBRL_DATA_DIR").map_or_else(
            || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mnist"),
            PathBuf::from,
        )
    }

    #[test]
    fn loads_the_shared_files_in_the_authors_split() {
        let dir = shared();
        let m = load(&dir).unwrap_or_else(|e| {
            panic!("MNIST is expected in ../shared/data/mnist or PROBRL_DATA_DIR: {e}")
        });
        assert_eq!(
            (m.train.len(), m.valid.len(), m.test.len()),
            (55_000, 5_000, 10_000)
        );
        assert!(m.train.images.iter().all(|&p| p <= 1));
        // The training file starts 5, 0, 4, 1, 9: those images validate (TF 1's split).
        assert_eq!(&m.valid.labels[..5], &[5, 0, 4, 1, 9]);
        // About 13% of binarised MNIST pixels are on.
        let on = m.test.images.iter().map(|&p| p as f64).sum::<f64>() / m.test.images.len() as f64;
        assert!((0.10..0.16).contains(&on), "{on}");
        let mut counts = [0usize; 10];
        m.train.labels.iter().for_each(|&l| counts[l as usize] += 1);
        assert!(counts.iter().all(|&c| c > 4_500), "{counts:?}");
    }

    #[test]
    fn rejects_missing_truncated_and_wrong_magic_files() {
        let dir = tempfile::tempdir().unwrap();
        let e = load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("missing"), "{e}");
        let mut labels = vec![0, 0, 8, 1, 0, 0, 0xea, 0x60];
        labels.extend(std::iter::repeat_n(3u8, 60_000));
        let mut images = vec![0, 0, 8, 3, 0, 0, 0xea, 0x60, 0, 0, 0, 28, 0, 0, 0, 28];
        images.extend(std::iter::repeat_n(200u8, 100));
        std::fs::write(dir.path().join("train-labels-idx1-ubyte"), &labels).unwrap();
        std::fs::write(dir.path().join("train-images-idx3-ubyte"), &images).unwrap();
        let e = load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        images[3] = 7;
        std::fs::write(dir.path().join("train-images-idx3-ubyte"), &images).unwrap();
        let e = load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("magic number"), "{e}");
        std::fs::write(dir.path().join("train-images-idx3-ubyte"), b"").unwrap();
        std::fs::write(dir.path().join("t10k-images-idx3-ubyte.gz"), b"not gzip").unwrap();
        assert!(
            load(dir.path())
                .unwrap_err()
                .to_string()
                .contains("truncated idx header")
        );
    }
}
