//! Bounded memory: a run's large allocations, estimated from its config before any is
//! made, are compared with the memory the machine has available (or a limit set with
//! [`set_limit`], `--max-memory` on the command line); a config that would not fit is
//! an error naming the key and the size — not an abort of the allocator, not the
//! kernel's OOM killer half-way through a run.

use std::sync::atomic::{AtomicU64, Ordering};

/// One large allocation a config asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct Need {
    /// The config key(s) that size it ("hidden", "buffer_size").
    pub key: String,
    /// What it is ("network parameters").
    pub what: &'static str,
    /// Its size in bytes (wide enough that no product of config values overflows).
    pub bytes: u128,
}

/// The explicit limit in bytes (0: none, use what the machine has available).
static LIMIT: AtomicU64 = AtomicU64::new(0);

/// Sets the memory a run may use (`--max-memory`), instead of what is available.
pub fn set_limit(bytes: u64) {
    LIMIT.store(bytes, Ordering::SeqCst);
}

/// The machine's available memory (`MemAvailable` of /proc/meminfo), if known.
pub fn available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The limit [`check`] applies: [`set_limit`]'s, else [`available`], and where it
/// came from.
pub fn limit() -> Option<(u64, &'static str)> {
    match LIMIT.load(Ordering::SeqCst) {
        0 => available().map(|b| (b, "available on this machine")),
        set => Some((set, "allowed by --max-memory")),
    }
}

/// `bytes` for people: `512 B`, `3.4 MiB`, `2.1e16 B` past a pebibyte.
pub fn human(bytes: u128) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    if bytes >= 1 << 60 {
        return format!("{:.1e} B", bytes as f64);
    }
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}

/// A size as `--max-memory` takes it: bytes, or a number with K, M, G or T (powers of
/// 1,024; an optional `iB` or `B`): `512M`, `4G`, `1.5GiB`.
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let digits = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(digits);
    let number: f64 = number
        .parse()
        .map_err(|_| format!("{text:?} is not a size (e.g. 512M, 4G)"))?;
    let scale = match unit
        .trim()
        .to_ascii_uppercase()
        .trim_end_matches("IB")
        .trim_end_matches('B')
    {
        "" => 1u64,
        "K" => 1 << 10,
        "M" => 1 << 20,
        "G" => 1 << 30,
        "T" => 1 << 40,
        other => {
            return Err(format!(
                "unknown unit {other:?} in {text:?} (use K, M, G or T)"
            ));
        }
    };
    let bytes = number * scale as f64;
    if !(bytes.is_finite() && bytes >= 1.0 && bytes < u64::MAX as f64) {
        return Err(format!("{text:?} is not a size above one byte"));
    }
    Ok(bytes as u64)
}

/// Checks that `needs` fit in the [`limit`]; the error names the total, the largest
/// need with its key, and the limit. Without a known limit, only sizes beyond any
/// machine's address space (2⁶³ bytes) are refused.
pub fn check(needs: &[Need]) -> Result<(), String> {
    let total: u128 = needs.iter().map(|n| n.bytes).sum();
    let (limit, source) =
        limit().map_or((i64::MAX as u128, "addressable"), |(b, s)| (b as u128, s));
    if total <= limit {
        return Ok(());
    }
    let largest = needs
        .iter()
        .max_by_key(|n| n.bytes)
        .expect("a total above zero has a need");
    Err(format!(
        "the run needs about {} of memory, more than the {} {source}; the largest part: {} ({}), {}{}",
        human(total),
        human(limit),
        largest.what,
        largest.key,
        human(largest.bytes),
        if source == "available on this machine" {
            "; lower it, or set --max-memory if the estimate is wrong"
        } else {
            ""
        }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_print() {
        assert_eq!(parse_size("4096").unwrap(), 4096);
        assert_eq!(parse_size("512M").unwrap(), 512 << 20);
        assert_eq!(parse_size("4G").unwrap(), 4 << 30);
        assert_eq!(parse_size("1.5GiB").unwrap(), 3 << 29);
        assert!(parse_size("4X").is_err() && parse_size("").is_err() && parse_size("-1").is_err());
        assert_eq!(human(512), "512 B");
        assert_eq!(human(3 << 29), "1.5 GiB");
        assert_eq!(human(4 * 10u128.pow(16)), "35.5 PiB");
        assert_eq!(human(4 * 10u128.pow(19)), "4.0e19 B");
    }

    #[test]
    fn a_need_beyond_the_limit_names_its_key() {
        let needs = [
            Need {
                key: "buffer_size".into(),
                what: "the replay buffer",
                bytes: 10 << 20,
            },
            Need {
                key: "hidden".into(),
                what: "network parameters",
                bytes: 4 * 10u128.pow(16),
            },
        ];
        let error = check(&needs).unwrap_err();
        assert!(error.contains("(hidden), 35.5 PiB"), "{error}");
        assert!(check(&needs[..1]).is_ok());
        assert!(available().is_some_and(|b| b > 0));
    }
}
