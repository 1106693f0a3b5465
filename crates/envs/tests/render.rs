//! The classic control and Box2D renderers against Gymnasium's `rgb_array` frames at
//! fixed states and along fixed action sequences (`scripts/gen_render_fixtures.py`:
//! Gymnasium 1.4.0, pygame-ce 2.5.8).
//!
//! Tolerance: the shapes (SDL_gfx's filled polygons and circles, lines) cover the same
//! pixels; only anti-aliased edge pixels may differ in shade. So at most 0.1 % of a
//! frame's pixels may differ by more than 48 in a channel, and the mean absolute
//! difference over all channels must stay under 0.1 (of 255). Measured: CartPole,
//! Acrobot and Pendulum 0.002 % and 0.003 at most, MountainCar 0.022 % and 0.040 (the
//! track's anti-aliased line). A shape one pixel off fails.

use probrl_envs::make;
use serde_json::Value;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/render");

fn read_png(path: &str) -> (usize, usize, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).unwrap_or_else(|e| panic!("{path}: {e}")),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    let rgb = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        other => panic!("{path}: {other:?}"),
    };
    (info.width as usize, info.height as usize, rgb)
}

/// (share of pixels off by more than 48 in a channel, mean absolute difference).
fn difference(a: &[u8], b: &[u8]) -> (f64, f64) {
    let pixels = a.len() / 3;
    let far = a
        .chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(p, q)| p.iter().zip(*q).any(|(x, y)| x.abs_diff(*y) > 48))
        .count();
    let total: u64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    (far as f64 / pixels as f64, total as f64 / a.len() as f64)
}

#[test]
fn classic_control_frames_match_gymnasiums() {
    let states: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{FIXTURES}/states.json")).unwrap())
            .unwrap();
    let mut checked = 0;
    for (env_id, list) in states.as_object().unwrap() {
        let mut env = make(env_id).unwrap();
        env.reset(Some(0)).unwrap();
        for (i, state) in list.as_array().unwrap().iter().enumerate() {
            let state: Vec<f64> = state
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            env.set_state(&state).unwrap();
            let frame = env.render().unwrap();
            let (w, h, expected) = read_png(&format!("{FIXTURES}/{env_id}-{i}.png"));
            assert_eq!((frame.width, frame.height), (w, h), "{env_id} {i}");
            let (far, mean) = difference(&frame.rgb, &expected);
            eprintln!(
                "{env_id} {i}: {:.3} % of pixels off by > 48, mean |Δ| {mean:.3}",
                100.0 * far
            );
            assert!(
                far <= 0.001 && mean < 0.1,
                "{env_id} state {i}: {far} {mean}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 14, "{checked} frames");
}

/// The action at `step` of a trajectory: an integer (discrete) or a list (continuous).
fn action(value: &Value) -> Vec<f64> {
    match value {
        Value::Array(a) => a.iter().map(|v| v.as_f64().unwrap()).collect(),
        v => vec![v.as_f64().unwrap()],
    }
}

/// Replays `file`'s action sequences from their seeds on a rendering and a plain
/// environment, a frame drawn after every step as Gymnasium's recorder does, and checks
/// the listed frames against the fixtures within `(far, mean)` (see
/// [`difference`]) and that rendering changes no observation or reward. Returns the
/// frames checked, or `None` where the first frame says there is no renderer.
fn check_trajectories(file: &str, (far_max, mean_max): (f64, f64)) -> Option<usize> {
    use probrl_envs::Action;
    fn act<'a>(value: &Value, a: &'a [f64]) -> Action<'a> {
        match value {
            Value::Array(_) => Action::Continuous(a),
            _ => Action::Discrete(a[0] as usize),
        }
    }
    let runs: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{FIXTURES}/{file}")).unwrap())
            .unwrap();
    let mut checked = 0;
    for (env_id, run) in runs.as_object().unwrap() {
        let seed = run["seed"].as_u64().unwrap();
        let frames: Vec<u64> = run["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let mut env = make(env_id).unwrap();
        let mut plain = make(env_id).unwrap();
        env.set_rendering(true);
        let first = env.reset(Some(seed)).unwrap().0.to_vec();
        assert_eq!(first, plain.reset(Some(seed)).unwrap().0, "{env_id}");
        for (step, value) in run["actions"].as_array().unwrap().iter().enumerate() {
            let step = step as u64 + 1;
            let a = action(value);
            let t = env.step(act(value, &a)).unwrap();
            let (obs, reward) = (t.obs.to_vec(), t.reward);
            let u = plain.step(act(value, &a)).unwrap();
            assert_eq!(
                (obs.as_slice(), reward),
                (u.obs, u.reward),
                "{env_id} step {step}"
            );
            let frame = match env.render() {
                Ok(frame) => frame,
                Err(probrl_envs::EnvError::Unavailable(why)) if checked == 0 => {
                    eprintln!("skipped: {env_id} has no renderer here: {why}");
                    return None;
                }
                Err(e) => panic!("{env_id} step {step}: {e}"),
            };
            if frames.contains(&step) {
                let (w, h, expected) = read_png(&format!("{FIXTURES}/{env_id}-step{step}.png"));
                assert_eq!((frame.width, frame.height), (w, h), "{env_id} {step}");
                let (far, mean) = difference(&frame.rgb, &expected);
                eprintln!(
                    "{env_id} step {step}: {:.3} % of pixels off by > 48, mean |Δ| {mean:.3}",
                    100.0 * far
                );
                assert!(
                    far <= far_max && mean < mean_max,
                    "{env_id} step {step}: {far} {mean}"
                );
                checked += 1;
            }
        }
    }
    Some(checked)
}

/// The Box2D tasks. Tighter than classic control's tolerance, since the exhaust is
/// small: at most 0.03 % of the pixels off by more than 48 and a mean |Δ| under 0.03
/// (measured: 0.012 % and 0.013 at most; exhaust that does not fade gives 0.079 % and
/// 0.130).
#[test]
#[cfg(feature = "box2d")]
fn box2d_frames_match_gymnasiums() {
    let checked = check_trajectories("trajectories.json", (0.0003, 0.03));
    assert!(checked.is_some_and(|n| n >= 11), "{checked:?} frames");
}

/// The MuJoCo tasks through MuJoCo's offscreen renderer, against Gymnasium's frames
/// rendered by MuJoCo's EGL backend on Mesa's software driver. Measured with that
/// driver: identical, pixel for pixel. Another driver (a GPU's) shades and smooths
/// edges its own way, so the tolerance is the model's shape: at most 2 % of the pixels
/// off by more than 48, a mean |Δ| under 3 (a camera a few centimetres off, or a
/// frame from the wrong state, fails). Skips, saying so, where nothing can render.
#[test]
#[cfg(feature = "mujoco")]
fn mujoco_frames_match_gymnasiums() {
    if let Some(checked) = check_trajectories("mujoco-trajectories.json", (0.02, 3.0)) {
        assert!(checked >= 3, "{checked} frames");
    }
}

#[test]
fn a_frame_shows_the_state_and_rendering_needs_a_reset() {
    // The cart moves right in the picture when x grows: the frames differ.
    let mut env = make("CartPole-v1").unwrap();
    assert!(env.render().is_err(), "render before reset");
    env.reset(Some(0)).unwrap();
    env.set_state(&[0.0, 0.0, 0.0, 0.0]).unwrap();
    let centre = env.render().unwrap();
    env.set_state(&[1.0, 0.0, 0.0, 0.0]).unwrap();
    let right = env.render().unwrap();
    let (far, _) = difference(&centre.rgb, &right.rgb);
    assert!(far > 0.005, "{far}");
}

/// The model's `track` camera follows the body: after the cheetah has moved, its frame
/// differs from the default view's; a camera the model lacks is an error.
#[test]
#[cfg(feature = "mujoco")]
fn mujoco_renders_from_a_named_camera() {
    let mut tracked = make("HalfCheetah-v5").unwrap();
    let mut plain = make("HalfCheetah-v5").unwrap();
    assert!(tracked.set_camera("no-such-camera").is_err());
    tracked.set_camera("track").unwrap();
    tracked.reset(Some(0)).unwrap();
    plain.reset(Some(0)).unwrap();
    let (a, b) = match (tracked.render(), plain.render()) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => return eprintln!("skipped: no renderer here: {e}"),
    };
    assert_eq!((a.width, a.height), (b.width, b.height));
    let (far, _) = difference(&a.rgb, &b.rgb);
    assert!(far > 0.05, "the track camera's view is another: {far}");
}
