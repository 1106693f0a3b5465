//! Box2D tasks (Gymnasium's `box2d` family) on real Box2D through `wrapped2d`.
//!
//! A Box2D world cannot be copied, so snapshots record the RNG state at the last reset
//! and the actions since; [`Env::restore`](crate::Env::restore) rebuilds the world and
//! replays them (cost: one physics step per step of the episode so far). Box2D is
//! deterministic and every episode starts from a fresh world, so the replay
//! reproduces the state bit for bit.

mod bipedal_walker;
mod lunar_lander;

pub use bipedal_walker::BipedalWalker;
pub use lunar_lander::LunarLander;

use probrl_rng::NumpyRng;

use crate::env::{EnvError, Snapshot, reseed};

/// Makes `f64` world coordinates Box2D's `f32` vector.
fn vec2(x: f64, y: f64) -> wrapped2d::b2::Vec2 {
    wrapped2d::b2::Vec2 {
        x: x as f32,
        y: y as f32,
    }
}

/// The episode record behind replay snapshots: the env's NumPy generator, its state
/// at the start of the episode, and the actions applied since.
#[derive(Clone)]
struct EpisodeRecord<A> {
    rng: NumpyRng,
    seeded: bool,
    rng_at_reset: NumpyRng,
    actions: Vec<A>,
}

/// What a replay snapshot holds. `variant` tells apart the configurations of one task
/// (continuous engines, hardcore terrain) whose snapshots must not be mixed.
struct ReplaySnapshot<A> {
    variant: u8,
    started: bool,
    record: EpisodeRecord<A>,
    rng_now: NumpyRng,
}

impl<A: Clone + Send + Sync + 'static> EpisodeRecord<A> {
    fn new() -> Self {
        Self {
            rng: NumpyRng::new(0),
            seeded: false,
            rng_at_reset: NumpyRng::new(0),
            actions: Vec::new(),
        }
    }

    /// Gymnasium's `super().reset(seed=seed)`.
    fn reseed(&mut self, seed: Option<u64>) {
        reseed(&mut self.rng, &mut self.seeded, seed);
    }

    /// Marks the start of an episode drawn from the current RNG.
    fn begin_episode(&mut self) {
        self.rng_at_reset = self.rng.clone();
        self.actions.clear();
    }

    fn snapshot(&self, variant: u8, started: bool) -> Snapshot {
        Snapshot::new(ReplaySnapshot {
            variant,
            started,
            record: self.clone(),
            rng_now: self.rng.clone(),
        })
    }

    /// Takes over a snapshot's record and rewinds the RNG to the start of its episode.
    /// Returns the actions to replay after rebuilding the episode, or `None` if the
    /// snapshot was taken before the first reset.
    fn restore(
        &mut self,
        snapshot: &Snapshot,
        variant: u8,
        what: &str,
    ) -> Result<Option<Vec<A>>, EnvError> {
        let s = snapshot.downcast::<ReplaySnapshot<A>>()?;
        if s.variant != variant {
            return Err(EnvError::WrongSnapshot(format!(
                "{what} of another variant"
            )));
        }
        *self = s.record.clone();
        if !s.started {
            self.rng = s.rng_now.clone();
            return Ok(None);
        }
        self.rng = s.record.rng_at_reset.clone();
        Ok(Some(s.record.actions.clone()))
    }
}

/// `np.sign` of a float: +0 for ±0 (Rust's `signum` gives ±1 there).
fn np_sign(x: f32) -> f32 {
    if x == 0.0 { 0.0 } else { x.signum() }
}

/// A fixture's shape in the pixels of Gymnasium's Box2D renderers: each point is
/// pybox2d's `trans * v * SCALE`, the body's transform and the scale applied in
/// `float32` as Box2D does; a circle's radius is `radius * SCALE` in `float64`.
enum Outline {
    Polygon(Vec<(f64, f64)>),
    Circle((f64, f64), f64),
    Edge((f64, f64), (f64, f64)),
}

/// The outlines of `body`'s fixtures.
fn outlines<U: wrapped2d::user_data::UserDataTypes>(
    world: &wrapped2d::b2::World<U>,
    body: wrapped2d::b2::BodyHandle,
    scale: f32,
) -> Vec<Outline> {
    use wrapped2d::b2::UnknownShape;
    let body = world.body(body);
    let t = body.transform().clone();
    let point = |v: &wrapped2d::b2::Vec2| {
        let x = (t.rot.cos * v.x - t.rot.sin * v.y) + t.pos.x;
        let y = (t.rot.sin * v.x + t.rot.cos * v.y) + t.pos.y;
        (f64::from(x * scale), f64::from(y * scale))
    };
    body.fixtures()
        .filter_map(|(_, fixture)| match &*fixture.borrow().shape() {
            UnknownShape::Polygon(p) => Some(Outline::Polygon(
                (0..p.vertex_count()).map(|i| point(p.vertex(i))).collect(),
            )),
            UnknownShape::Circle(c) => Some(Outline::Circle(
                point(&c.position()),
                f64::from(c.radius()) * f64::from(scale),
            )),
            UnknownShape::Edge(e) => Some(Outline::Edge(point(&e.v1()), point(&e.v2()))),
            _ => None,
        })
        .collect()
}
