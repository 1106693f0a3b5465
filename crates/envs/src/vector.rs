//! N copies of an environment stepped in parallel by a persistent team of threads.
//!
//! Each copy owns its RNG, so results are identical for any number of threads. Reset
//! seeds follow Gymnasium's vector convention (copy i gets seed + i). Finished episodes
//! reset in the same step (Stable-Baselines3's convention): the returned observation
//! is the new episode's first, and the last observation of the finished episode is
//! kept in [`VecEnv::final_observation`].
//!
//! Why not a rayon `par_iter` per step (what this module used before): measured on the
//! 2-vCPU machine, two Humanoid-v5 copies stepped that way ran only 1.23× faster on two
//! threads than on one, although each copy's step takes ~180 µs — a sleeping pool
//! thread takes tens of microseconds to wake on a virtual machine, and work stealing
//! moves copies between cores, so their MuJoCo data migrates between caches. Here the
//! copies are split once into contiguous blocks: the calling thread steps block 0 and
//! each helper thread always steps the same block, spinning (not sleeping) for a while
//! between steps. When a whole step is cheaper than handing work over (classic control
//! with few copies), the calling thread steps every block itself.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::env::{Env, EnvError};
use crate::registry::make;
use crate::space::{Action, Space};

/// How long a helper spins for the next step before it sleeps on a condition variable.
const SPIN_BEFORE_SLEEP: Duration = Duration::from_millis(2);
/// Steps estimated to cost more than this go to the helpers, and back to the calling
/// thread alone below half of it (the default of [`VecEnv::set_parallel_above`]).
const PARALLEL_ABOVE: Duration = Duration::from_micros(100);

/// The threads this machine runs at once (what [`VecEnv::new`] uses).
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |t| t.get())
}

/// One copy and the results of its last step.
struct Slot {
    env: Box<dyn Env>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// Last observation of the episode that ended in the last step (reused buffer).
    final_obs: Vec<f64>,
    finished: bool,
    /// The action for the next step, owned so that a helper thread can read it.
    action: OwnedAction,
}

/// An [`Action`] with owned, reused storage.
#[derive(Clone, Debug)]
enum OwnedAction {
    Discrete(usize),
    Continuous(Vec<f64>),
    MultiDiscrete(Vec<usize>),
}

impl OwnedAction {
    fn set(&mut self, action: Action<'_>) {
        match (self, action) {
            (OwnedAction::Continuous(own), Action::Continuous(v)) => {
                own.clear();
                own.extend_from_slice(v);
            }
            (OwnedAction::MultiDiscrete(own), Action::MultiDiscrete(v)) => {
                own.clear();
                own.extend_from_slice(v);
            }
            (own, action) => {
                *own = match action {
                    Action::Discrete(a) => OwnedAction::Discrete(a),
                    Action::Continuous(v) => OwnedAction::Continuous(v.to_vec()),
                    Action::MultiDiscrete(v) => OwnedAction::MultiDiscrete(v.to_vec()),
                }
            }
        }
    }

    fn as_action(&self) -> Action<'_> {
        match self {
            OwnedAction::Discrete(a) => Action::Discrete(*a),
            OwnedAction::Continuous(v) => Action::Continuous(v),
            OwnedAction::MultiDiscrete(v) => Action::MultiDiscrete(v),
        }
    }
}

/// What a block does when asked.
#[derive(Clone, Copy, Debug)]
enum Command {
    /// Step every copy with its stored action, resetting finished episodes.
    Step,
    /// Reset every copy, copy i with `seed + i`.
    Reset(Option<u64>),
}

/// A contiguous run of copies with their observations, stepped by one thread.
struct Block {
    /// Index of the block's first copy in the vector.
    first: usize,
    slots: Vec<Slot>,
    /// Observations, `slots.len() × d`.
    obs: Vec<f64>,
    command: Command,
    /// The first error of the last command, if any.
    error: Option<EnvError>,
}

impl Block {
    /// A block of `envs`, the first being copy `first` of the vector.
    fn new(first: usize, envs: Vec<Box<dyn Env>>) -> Self {
        let d = envs.first().map_or(0, |e| e.observation_space().flat_dim());
        Self {
            first,
            obs: vec![0.0; envs.len() * d],
            slots: envs
                .into_iter()
                .map(|env| Slot {
                    env,
                    reward: 0.0,
                    terminated: false,
                    truncated: false,
                    final_obs: vec![0.0; d],
                    finished: false,
                    action: OwnedAction::Discrete(0),
                })
                .collect(),
            command: Command::Step,
            error: None,
        }
    }

    /// Runs the current command over the block's copies.
    fn run(&mut self) {
        let d = self.obs.len() / self.slots.len();
        let command = self.command;
        let result = catch_unwind(AssertUnwindSafe(|| {
            for (j, (slot, out)) in self
                .slots
                .iter_mut()
                .zip(self.obs.chunks_mut(d))
                .enumerate()
            {
                match command {
                    Command::Reset(seed) => {
                        let i = (self.first + j) as u64;
                        let (obs, _) = slot.env.reset(seed.map(|s| s.wrapping_add(i)))?;
                        out.copy_from_slice(obs);
                        slot.reward = 0.0;
                        slot.terminated = false;
                        slot.truncated = false;
                        slot.finished = false;
                    }
                    Command::Step => step_slot(slot, out)?,
                }
            }
            Ok(())
        }));
        self.error = match result {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(e),
            Err(_) => Some(EnvError::InvalidState(format!(
                "an environment panicked while stepping copies {}..{}",
                self.first,
                self.first + self.slots.len()
            ))),
        };
    }
}

/// Steps one copy with its stored action, resetting it when the episode ends.
fn step_slot(slot: &mut Slot, out: &mut [f64]) -> Result<(), EnvError> {
    let t = slot.env.step(slot.action.as_action())?;
    slot.reward = t.reward;
    slot.terminated = t.terminated;
    slot.truncated = t.truncated;
    slot.finished = t.terminated || t.truncated;
    if slot.finished {
        slot.final_obs.copy_from_slice(t.obs);
        let (obs, _) = slot.env.reset(None)?;
        out.copy_from_slice(obs);
    } else {
        out.copy_from_slice(t.obs);
    }
    Ok(())
}

/// Where a block's environments come from.
enum Source {
    /// Made from a registered ID by the thread that steps them.
    Make(String),
    /// Made by the caller.
    Built(Vec<Box<dyn Env>>),
}

impl Source {
    fn envs(self, count: usize) -> Result<Vec<Box<dyn Env>>, EnvError> {
        match self {
            Source::Make(id) => (0..count).map(|_| make(&id)).collect(),
            Source::Built(envs) => Ok(envs),
        }
    }
}

/// What the calling thread and one helper share.
struct Shared {
    block: Mutex<Block>,
    /// Bumped by the calling thread to hand out a command.
    epoch: AtomicU64,
    /// The last epoch the helper finished.
    done: AtomicU64,
    /// The helper sleeps on `wake` (set under `sleep`'s lock).
    sleeping: AtomicBool,
    /// How long the helper spins before sleeping: zero when there are more threads
    /// than cores, where a spinning helper would take a core from the others.
    spin: Duration,
    stop: AtomicBool,
    sleep: Mutex<()>,
    wake: Condvar,
}

/// A helper thread and its block.
struct Helper {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

fn lock(block: &Mutex<Block>) -> MutexGuard<'_, Block> {
    // A panic inside `Block::run` is caught there, so poisoning cannot carry a
    // half-stepped state that anyone relies on; the error is reported instead.
    block
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Helper {
    /// Starts a helper for copies `first..first + count`; its thread makes (or takes)
    /// the environments itself, so that their memory comes from its own allocator
    /// arena: copies made by one thread and stepped by two share cache lines (measured:
    /// 7% slower per copy). `ready` receives the outcome of building the block.
    fn spawn(
        first: usize,
        count: usize,
        source: Source,
        spin: Duration,
        ready: std::sync::mpsc::Sender<Result<(), EnvError>>,
    ) -> Result<Self, EnvError> {
        let shared = Arc::new(Shared {
            block: Mutex::new(Block::new(first, Vec::new())),
            epoch: AtomicU64::new(0),
            done: AtomicU64::new(0),
            sleeping: AtomicBool::new(false),
            spin,
            stop: AtomicBool::new(false),
            sleep: Mutex::new(()),
            wake: Condvar::new(),
        });
        let worker = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("probrl-vecenv".into())
            .spawn(move || {
                let built = source.envs(count).map(|envs| {
                    *lock(&worker.block) = Block::new(first, envs);
                });
                let ok = built.is_ok();
                let _ = ready.send(built);
                if ok {
                    helper_loop(&worker);
                }
            })
            .map_err(|e| EnvError::InvalidState(format!("cannot start a stepping thread: {e}")))?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    /// Hands out the block's current command (the block was set up under its lock).
    fn start(&self, epoch: u64) {
        let shared = &self.shared;
        shared.epoch.store(epoch, Ordering::SeqCst);
        if shared.sleeping.load(Ordering::SeqCst) {
            let _guard = shared.sleep.lock().unwrap_or_else(|p| p.into_inner());
            shared.wake.notify_one();
        }
    }

    /// Waits until the helper has finished `epoch`.
    fn wait(&self, epoch: u64) {
        let mut spins = 0u32;
        while self.shared.done.load(Ordering::Acquire) < epoch {
            spins += 1;
            if spins < 1 << 12 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        let next = self.shared.epoch.load(Ordering::SeqCst) + 1;
        self.start(next);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// A helper's life: wait for an epoch (spinning, then sleeping), run the block, report.
fn helper_loop(shared: &Shared) {
    let mut seen = 0u64;
    loop {
        let started = Instant::now();
        let mut spins = 0u32;
        while shared.epoch.load(Ordering::Acquire) == seen {
            spins = spins.wrapping_add(1);
            std::hint::spin_loop();
            if spins.is_multiple_of(1024) && started.elapsed() >= shared.spin {
                let mut guard = shared.sleep.lock().unwrap_or_else(|p| p.into_inner());
                shared.sleeping.store(true, Ordering::SeqCst);
                while shared.epoch.load(Ordering::SeqCst) == seen {
                    guard = shared.wake.wait(guard).unwrap_or_else(|p| p.into_inner());
                }
                shared.sleeping.store(false, Ordering::SeqCst);
            }
        }
        seen = shared.epoch.load(Ordering::Acquire);
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        lock(&shared.block).run();
        shared.done.store(seen, Ordering::Release);
    }
}

/// Parallel copies of one environment.
pub struct VecEnv {
    /// Block 0, stepped by the calling thread.
    home: Block,
    /// Blocks 1.., one helper thread each.
    helpers: Vec<Helper>,
    n: usize,
    obs_dim: usize,
    action_space: Space,
    observation_space: Space,
    epoch: u64,
    /// Smoothed cost of stepping one copy, to decide whether helpers are worth waking.
    step_cost: Option<Duration>,
    /// Steps estimated to cost more than this go to the helpers.
    parallel_above: Duration,
    /// Whether steps currently go to the helpers (switched with hysteresis, so that
    /// copies do not migrate between caches at every step near the threshold).
    parallel_steps: bool,
    out: Outputs,
}

/// The gathered results of the last command, indexed by copy.
struct Outputs {
    /// Observations, `n × d`.
    obs: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    finished: Vec<bool>,
    /// Last observations of the episodes that finished, `n × d` (valid where finished).
    final_obs: Vec<f64>,
}

impl Outputs {
    /// Copies a block's results in.
    fn gather(&mut self, block: &Block, d: usize) {
        let first = block.first;
        self.obs[first * d..first * d + block.obs.len()].copy_from_slice(&block.obs);
        for (j, slot) in block.slots.iter().enumerate() {
            let i = first + j;
            self.rewards[i] = slot.reward;
            self.terminated[i] = slot.terminated;
            self.truncated[i] = slot.truncated;
            self.finished[i] = slot.finished;
            if slot.finished {
                self.final_obs[i * d..(i + 1) * d].copy_from_slice(&slot.final_obs);
            }
        }
    }
}

impl VecEnv {
    /// `n ≥ 1` copies of the registered environment `id`, with its time limit, stepped by
    /// as many threads as the machine has cores (at most one per copy).
    pub fn new(id: &str, n: usize) -> Result<Self, EnvError> {
        let threads = available_threads();
        Self::with_threads(id, n, threads)
    }

    /// `n ≥ 1` copies of `id` stepped by `threads ≥ 1` threads (the calling one included).
    pub fn with_threads(id: &str, n: usize, threads: usize) -> Result<Self, EnvError> {
        Self::build(n, threads, |_, _| Ok(Source::Make(id.to_string())))
    }

    /// Wraps existing environments (all with the same spaces; at least one), stepped by
    /// as many threads as the machine has cores.
    pub fn from_envs(envs: Vec<Box<dyn Env>>) -> Result<Self, EnvError> {
        let threads = available_threads();
        Self::from_envs_with_threads(envs, threads)
    }

    /// Wraps existing environments, stepped by `threads ≥ 1` threads.
    pub fn from_envs_with_threads(
        envs: Vec<Box<dyn Env>>,
        threads: usize,
    ) -> Result<Self, EnvError> {
        if let Some(first) = envs.first()
            && let Some(i) = envs.iter().position(|e| {
                e.action_space() != first.action_space()
                    || e.observation_space() != first.observation_space()
            })
        {
            return Err(EnvError::InvalidState(format!(
                "copy {i} has other spaces than copy 0"
            )));
        }
        let mut envs = envs.into_iter();
        let n = envs.len();
        Self::build(n, threads, |_, count| {
            Ok(Source::Built(envs.by_ref().take(count).collect()))
        })
    }

    /// `n` copies in blocks of equal length (the last may be shorter), one per thread;
    /// `source(first, count)` says where each block's environments come from.
    fn build(
        n: usize,
        threads: usize,
        mut source: impl FnMut(usize, usize) -> Result<Source, EnvError>,
    ) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::InvalidState(
                "a vector environment needs at least one copy".into(),
            ));
        }
        if threads == 0 {
            return Err(EnvError::InvalidState(
                "a vector environment needs at least one thread".into(),
            ));
        }
        let block_len = n.div_ceil(threads.min(n));
        let home = Block::new(0, source(0, block_len.min(n))?.envs(block_len.min(n))?);
        let (ready, built) = std::sync::mpsc::channel();
        let cores = available_threads();
        let spin = if n.div_ceil(block_len) <= cores {
            SPIN_BEFORE_SLEEP
        } else {
            Duration::ZERO
        };
        let mut helpers = Vec::new();
        for first in (block_len..n).step_by(block_len) {
            let count = block_len.min(n - first);
            let source = source(first, count)?;
            helpers.push(Helper::spawn(first, count, source, spin, ready.clone())?);
        }
        drop(ready);
        for outcome in built.iter().take(helpers.len()) {
            outcome?;
        }
        let action_space = home.slots[0].env.action_space().clone();
        let observation_space = home.slots[0].env.observation_space().clone();
        let d = observation_space.flat_dim();
        Ok(Self {
            home,
            helpers,
            n,
            obs_dim: d,
            action_space,
            observation_space,
            epoch: 0,
            step_cost: None,
            parallel_above: PARALLEL_ABOVE,
            parallel_steps: false,
            out: Outputs {
                obs: vec![0.0; n * d],
                rewards: vec![0.0; n],
                terminated: vec![false; n],
                truncated: vec![false; n],
                finished: vec![false; n],
                final_obs: vec![0.0; n * d],
            },
        })
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: a vector environment has at least one copy.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Threads that step the copies (the calling one included).
    pub fn threads(&self) -> usize {
        1 + self.helpers.len()
    }

    /// Steps whose estimated cost (all copies, from the calling thread's recent steps)
    /// exceeds `threshold` go to the helper threads; they come back to the calling
    /// thread alone when it falls below half of it (handing a step over costs a few
    /// microseconds, and per-copy results cross between caches). Default 100 µs; zero
    /// uses the helpers from the second step on. Results do not depend on it.
    pub fn set_parallel_above(&mut self, threshold: Duration) {
        self.parallel_above = threshold;
    }

    /// The action space of one copy.
    pub fn action_space(&self) -> &Space {
        &self.action_space
    }

    /// The observation space of one copy.
    pub fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    /// Resets every copy (copy i with `seed + i`); returns the observations, `n × d`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<&[f64], EnvError> {
        self.run(Command::Reset(seed), &[])?;
        Ok(&self.out.obs)
    }

    /// Steps copy i with `actions[i]`, in parallel, resetting finished episodes.
    pub fn step(&mut self, actions: &[Action<'_>]) -> Result<(), EnvError> {
        if actions.len() != self.n {
            return Err(EnvError::InvalidAction(format!(
                "{} actions for {} environments",
                actions.len(),
                self.n
            )));
        }
        self.run(Command::Step, actions)
    }

    /// Runs `command` over every block (on the helpers when that pays), then gathers
    /// the results; the first error, by copy index, is returned.
    fn run(&mut self, command: Command, actions: &[Action<'_>]) -> Result<(), EnvError> {
        // Helpers are worth waking only when the step costs more than handing it over;
        // resets always go to them.
        let parallel = !self.helpers.is_empty()
            && (matches!(command, Command::Reset(_)) || self.parallel_steps);
        self.epoch += 1;
        for helper in &self.helpers {
            prepare(&mut lock(&helper.shared.block), command, actions);
            if parallel {
                helper.start(self.epoch);
            }
        }
        prepare(&mut self.home, command, actions);
        let started = Instant::now();
        self.home.run();
        if matches!(command, Command::Step) {
            // Exponential smoothing over about 16 steps.
            let per_copy = started.elapsed() / self.home.slots.len() as u32;
            let cost = self
                .step_cost
                .map_or(per_copy, |c| (c * 15 + per_copy) / 16);
            self.step_cost = Some(cost);
            let total = cost * self.n as u32;
            if total > self.parallel_above {
                self.parallel_steps = true;
            } else if total < self.parallel_above / 2 {
                self.parallel_steps = false;
            }
        }
        let d = self.obs_dim;
        let mut first_error = self.home.error.take();
        self.out.gather(&self.home, d);
        for helper in &self.helpers {
            if parallel {
                helper.wait(self.epoch);
            }
            let mut block = lock(&helper.shared.block);
            if !parallel {
                block.run();
            }
            let error = block.error.take();
            if first_error.is_none() {
                first_error = error;
            }
            self.out.gather(&block, d);
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Current observations, `n × d`.
    pub fn observations(&self) -> &[f64] {
        &self.out.obs
    }

    /// Rewards of the last step.
    pub fn rewards(&self) -> &[f64] {
        &self.out.rewards
    }

    /// Termination flags of the last step.
    pub fn terminated(&self) -> &[bool] {
        &self.out.terminated
    }

    /// Truncation flags of the last step.
    pub fn truncated(&self) -> &[bool] {
        &self.out.truncated
    }

    /// The last observation of an episode that finished in the last step.
    pub fn final_observation(&self, i: usize) -> Option<&[f64]> {
        let d = self.obs_dim;
        self.out
            .finished
            .get(i)
            .copied()
            .unwrap_or(false)
            .then(|| &self.out.final_obs[i * d..(i + 1) * d])
    }

    /// Calls `f` with copy `i` (e.g. to snapshot it), or `None` if there is no copy `i`.
    pub fn with_env<R>(&mut self, i: usize, f: impl FnOnce(&mut dyn Env) -> R) -> Option<R> {
        if i >= self.n {
            return None;
        }
        let block_len = self.home.slots.len();
        let (b, j) = (i / block_len, i % block_len);
        if b == 0 {
            return Some(f(self.home.slots[j].env.as_mut()));
        }
        let mut block = lock(&self.helpers[b - 1].shared.block);
        Some(f(block.slots[j].env.as_mut()))
    }
}

/// Sets a block's command and, for a step, its copies' actions.
fn prepare(block: &mut Block, command: Command, actions: &[Action<'_>]) {
    block.command = command;
    if let Command::Step = command {
        let range = block.first..block.first + block.slots.len();
        for (slot, action) in block.slots.iter_mut().zip(&actions[range]) {
            slot.action.set(*action);
        }
    }
}
