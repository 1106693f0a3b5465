//! `NumpyRng::standard_normal` against NumPy's `Generator(PCG64(seed)).standard_normal`,
//! from `scripts/gen_numpy_ziggurat.py` (which also writes the ziggurat tables): per seed
//! the first 64 draws, a hash of 200,000 draws' bit patterns (about 1,400 of them leave
//! the fast path, a few dozen through the tail) and the raw output that follows them,
//! which checks that the same number of 64-bit draws was consumed.

use probrl_rng::NumpyRng;
use serde_json::Value;

/// FNV-1a over the little-endian bytes of each value, as the generator script hashes.
fn fnv1a(values: &[f64]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for byte in values.iter().flat_map(|v| v.to_le_bytes()) {
        hash = (hash ^ byte as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

#[test]
fn standard_normal_is_numpys_bit_for_bit() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/numpy_normal.json"
    );
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let hex = |v: &Value| u64::from_str_radix(v.as_str().unwrap(), 16).unwrap();
    for case in fixture["seeds"].as_array().unwrap() {
        let seed = case["seed"].as_u64().unwrap();
        let mut rng = NumpyRng::new(seed as u128);
        let draws: Vec<f64> = (0..case["draws"].as_u64().unwrap())
            .map(|_| rng.standard_normal())
            .collect();
        let first: Vec<f64> = case["first"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(draws[..first.len()], first[..], "seed {seed}: first draws");
        assert_eq!(
            fnv1a(&draws),
            hex(&case["fnv1a_bits"]),
            "seed {seed}: all draws"
        );
        assert_eq!(
            rng.next_u64(),
            hex(&case["next_raw"]),
            "seed {seed}: draws consumed"
        );
    }
}

#[test]
fn standard_normal_moments() {
    // Mean 0, variance 1, kurtosis 3 within 5 standard errors of a million draws.
    let mut rng = NumpyRng::new(7);
    let n = 1_000_000;
    let draws: Vec<f64> = (0..n).map(|_| rng.standard_normal()).collect();
    let moment = |k: i32| draws.iter().map(|x| x.powi(k)).sum::<f64>() / n as f64;
    let se = |variance: f64| 5.0 * (variance / n as f64).sqrt();
    assert!(moment(1).abs() < se(1.0), "mean {}", moment(1));
    assert!((moment(2) - 1.0).abs() < se(2.0), "variance {}", moment(2));
    assert!(
        (moment(4) - 3.0).abs() < se(96.0),
        "fourth moment {}",
        moment(4)
    );
    // The tail beyond the base layer's edge: P(|x| > 3.6541528853610088) = 2.58e-4.
    let tail = draws
        .iter()
        .filter(|x| x.abs() > 3.654_152_885_361_009)
        .count() as f64;
    let p = 2.0 * 0.000_129_016;
    assert!((tail / n as f64 - p).abs() < 5.0 * (p * (1.0 - p) / n as f64).sqrt());
}
