//! The classic control renderers against Gymnasium's `rgb_array` frames at fixed
//! states (`scripts/gen_render_fixtures.py`: Gymnasium 1.4.0, pygame 2.5).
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
    // Environments without a renderer say so.
    let mut lander = make("LunarLander-v3").unwrap();
    lander.reset(Some(0)).unwrap();
    assert!(
        lander
            .render()
            .unwrap_err()
            .to_string()
            .contains("cannot render")
    );
}
