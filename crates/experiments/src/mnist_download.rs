//! `probrl data mnist`: fetch the four standard MNIST files from the usual mirrors and
//! verify them by MD5, for users who are online. Tests and CI never download: they
//! read `../shared/data/mnist` (this module's tests use an in-memory fetcher).
//!
//! A file already present is accepted if the MD5 of its bytes is the standard `.gz`
//! digest **or** the MD5 of its decompressed content is the standard idx digest: some
//! copies (the workplace's among them) were re-compressed, which changes the `.gz`
//! bytes but not the data.

use std::io::Read;
use std::path::{Path, PathBuf};

use md5::{Digest, Md5};

use crate::{ExperimentError, write_atomic};

/// The mirrors tried in order (PyTorch's and TensorFlow's; LeCun's site now refuses
/// most automated downloads).
pub const MIRRORS: [&str; 2] = [
    "https://ossci-datasets.s3.amazonaws.com/mnist/",
    "https://storage.googleapis.com/cvdf-datasets/mnist/",
];

/// (file, MD5 of the standard `.gz`, MD5 of the decompressed idx file).
pub const FILES: [(&str, &str, &str); 4] = [
    (
        "train-images-idx3-ubyte.gz",
        "f68b3c2dcbeaaa9fbdd348bbdeb94873",
        "6bbc9ace898e44ae57da46a324031adb",
    ),
    (
        "train-labels-idx1-ubyte.gz",
        "d53e105ee54ea40749a09fcbcd1e9432",
        "a25bea736e30d166cdddb491f175f624",
    ),
    (
        "t10k-images-idx3-ubyte.gz",
        "9fb629c4189551a2d022fa330f9573f3",
        "2646ac647ad5339dbf082846283269ea",
    ),
    (
        "t10k-labels-idx1-ubyte.gz",
        "ec29112dd5afa0611ce80d1b7f02629c",
        "27ae3e4e09519cfbb04c329615203637",
    ),
];

/// What happened to one file.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct FileStatus {
    /// File name.
    pub file: String,
    /// `present` (already verified), `downloaded`, with the mirror used.
    pub action: String,
}

fn hex_md5(bytes: &[u8]) -> String {
    Md5::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Whether `bytes` are the standard file: its `.gz` digest, or the digest of its
/// decompressed content.
pub fn verify(bytes: &[u8], gz_md5: &str, content_md5: &str) -> bool {
    if hex_md5(bytes) == gz_md5 {
        return true;
    }
    let mut content = Vec::new();
    flate2::read::GzDecoder::new(bytes)
        .read_to_end(&mut content)
        .is_ok()
        && hex_md5(&content) == content_md5
}

/// Makes `dir` hold the four verified files, fetching missing or corrupt ones with
/// `fetch(url) -> bytes` from each mirror in turn. Files are written atomically, so an
/// interrupted download never leaves a truncated file behind.
pub fn download_with(
    dir: &Path,
    mirrors: &[&str],
    mut fetch: impl FnMut(&str) -> Result<Vec<u8>, String>,
) -> Result<Vec<FileStatus>, ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut statuses = Vec::new();
    for (file, gz_md5, content_md5) in FILES {
        let path: PathBuf = dir.join(file);
        if let Ok(bytes) = std::fs::read(&path)
            && verify(&bytes, gz_md5, content_md5)
        {
            statuses.push(FileStatus {
                file: file.into(),
                action: "present".into(),
            });
            continue;
        }
        let mut failures = Vec::new();
        let mut done = false;
        for mirror in mirrors {
            let url = format!("{mirror}{file}");
            match fetch(&url) {
                Ok(bytes) if verify(&bytes, gz_md5, content_md5) => {
                    write_atomic(&path, &bytes)?;
                    statuses.push(FileStatus {
                        file: file.into(),
                        action: format!("downloaded from {mirror}"),
                    });
                    done = true;
                    break;
                }
                Ok(bytes) => failures.push(format!(
                    "{url}: MD5 {} is not the standard {gz_md5}",
                    hex_md5(&bytes)
                )),
                Err(e) => failures.push(format!("{url}: {e}")),
            }
        }
        if !done {
            return Err(ExperimentError::Config(format!(
                "could not fetch a verified {file}: {}",
                failures.join("; ")
            )));
        }
    }
    Ok(statuses)
}

/// [`download_with`] over HTTPS from [`MIRRORS`].
pub fn download(dir: &Path) -> Result<Vec<FileStatus>, ExperimentError> {
    let agent = ureq::Agent::new_with_defaults();
    download_with(dir, &MIRRORS, |url| {
        let mut response = agent.get(url).call().map_err(|e| e.to_string())?;
        response
            .body_mut()
            .with_config()
            .limit(64 << 20)
            .read_to_vec()
            .map_err(|e| e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mnist::tests::shared;

    #[test]
    fn the_shared_files_verify_by_content() {
        for (file, gz, content) in FILES {
            let bytes = std::fs::read(shared().join(file)).unwrap();
            assert!(verify(&bytes, gz, content), "{file}");
            assert!(
                !verify(&bytes[..bytes.len() - 1], gz, content),
                "{file} truncated"
            );
        }
    }

    #[test]
    fn bad_mirrors_are_skipped_and_files_written_atomically() {
        let tmp = tempfile::tempdir().unwrap();
        let source = shared();
        let mut calls = Vec::new();
        let statuses = download_with(tmp.path(), &["bad://", "good://"], |url| {
            calls.push(url.to_string());
            if url.starts_with("bad://") {
                // A corrupt copy: rejected by MD5, so the next mirror is tried.
                Ok(b"not mnist".to_vec())
            } else {
                std::fs::read(source.join(url.trim_start_matches("good://")))
                    .map_err(|e| e.to_string())
            }
        })
        .unwrap();
        assert_eq!(calls.len(), 8);
        assert!(
            statuses
                .iter()
                .all(|s| s.action == "downloaded from good://")
        );
        crate::mnist::load(tmp.path()).unwrap();
        // A second call finds everything in place and fetches nothing.
        let again = download_with(tmp.path(), &["bad://"], |_| Err("offline".into())).unwrap();
        assert!(again.iter().all(|s| s.action == "present"));
        // Every mirror failing is one clear error naming each failure.
        std::fs::remove_file(tmp.path().join(FILES[1].0)).unwrap();
        let e = download_with(tmp.path(), &["a://", "b://"], |_| Err("offline".into()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a://train-labels") && e.contains("b://train-labels"),
            "{e}"
        );
    }
}
