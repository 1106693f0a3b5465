//! `probrl eval RUN_DIR`: a trained agent's episodes and their returns.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use probrl_agents::policy::Policy;
use serde_json::json;

/// Load a trained agent from its run directory and play evaluation episodes.
#[derive(Args)]
pub struct EvalArgs {
    /// The run directory (`probrl train … --out DIR`; it needs its checkpoint).
    run_dir: PathBuf,
    /// Episodes to play.
    #[arg(long, default_value_t = 5)]
    episodes: u64,
    /// Take the policy's mode (the default, as the training loop's evaluations do).
    #[arg(long, conflicts_with = "stochastic")]
    deterministic: bool,
    /// Sample each action from the policy instead of taking its mode.
    #[arg(long)]
    stochastic: bool,
    /// Seed of the episodes' resets and noise (default: the run's, which with the
    /// default episode count repeats the run's last evaluation).
    #[arg(long)]
    seed: Option<u64>,
    /// Act on this environment instead of the run's (one with the same observation and
    /// action shapes).
    #[arg(long)]
    env: Option<String>,
    /// Write the episodes as a video here: an animated GIF (`.gif`) or H.264 MP4
    /// (`.mp4`, through ffmpeg).
    #[arg(long, value_name = "PATH.{gif,mp4}")]
    video: Option<PathBuf>,
    /// Keep every Nth frame in the video (shorter files; the frame rate follows).
    #[arg(long, default_value_t = 1, requires = "video")]
    video_skip: usize,
    /// Film from the model's camera of this name (the MuJoCo tasks' `track` follows
    /// the body; Gymnasium's `camera_name`) instead of Gymnasium's default view.
    #[arg(long, value_name = "NAME", requires = "video")]
    camera: Option<String>,
    /// Shrink the video's frames this many times in each direction (smaller files).
    #[arg(long, default_value_t = 1, requires = "video")]
    video_scale: usize,
    /// Stop filming after this many frames (the episodes still run to their end).
    #[arg(long, requires = "video")]
    video_frames: Option<usize>,
    /// Print only the JSON line.
    #[arg(long)]
    quiet: bool,
}

/// Runs `probrl eval`: one line per episode, the mean ± std, and a JSON line last.
pub fn run(args: EvalArgs) -> Result<()> {
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    probrl_envs::set_quiet(args.quiet);
    let mut policy = Policy::load_on(&args.run_dir, args.env.as_deref())?;
    let mut env = probrl_envs::registry::make(policy.env_id())?;
    let seed = args.seed.unwrap_or(policy.seed());
    let index = policy.last_evaluation();
    let deterministic = !args.stochastic;
    let mut video = match &args.video {
        Some(path) => {
            if let Some(name) = &args.camera {
                env.set_camera(name)
                    .map_err(|e| anyhow::anyhow!("--camera {name}: {e}"))?;
            }
            Some(open_video(
                path,
                env.as_mut(),
                args.video_skip,
                args.video_scale,
            )?)
        }
        None => None,
    };
    let mut step = 0usize;
    let returns = policy.evaluate(
        env.as_mut(),
        (seed, index),
        args.episodes,
        deterministic,
        |env| {
            if let Some(writer) = &mut video
                && step.is_multiple_of(args.video_skip)
                && args.video_frames.is_none_or(|n| writer.frames() < n)
            {
                let frame = env.render()?.downscale(args.video_scale);
                writer.push(&frame.rgb)?;
            }
            step += 1;
            Ok(())
        },
    )?;
    let video = match video {
        Some(writer) => {
            let frames = writer.frames();
            Some((writer.finish()?, frames))
        }
        None => None,
    };
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    if !args.quiet {
        for (i, r) in returns.iter().enumerate() {
            println!("episode {}: return {r:.2}", i + 1);
        }
        println!(
            "{} on {}: {mean:.2} ± {std:.2} over {} episodes ({})",
            policy.algo(),
            policy.env_id(),
            returns.len(),
            if deterministic {
                "deterministic"
            } else {
                "stochastic"
            }
        );
    }
    println!(
        "{}",
        json!({
            "run": args.run_dir.display().to_string(),
            "algo": policy.algo(),
            "env": policy.env_id(),
            "seed": seed,
            "evaluation_index": index,
            "deterministic": deterministic,
            "returns": returns,
            "reset_seeds": policy.reset_seeds((seed, index), args.episodes),
            "mean": mean,
            "std": std,
            "video": video.as_ref().map(|(p, _)| p.display().to_string()),
            "video_frames": video.as_ref().map(|(_, n)| n),
        })
    );
    Ok(())
}

/// A video for the frames of `env` (reset once here to learn its size) shrunk `scale`
/// times, every `skip`th kept at the environment's frame rate divided by `skip`.
fn open_video(
    path: &std::path::Path,
    env: &mut dyn probrl_envs::Env,
    skip: usize,
    scale: usize,
) -> Result<probrl_run::video::VideoWriter> {
    if !matches!(
        path.extension().and_then(|e| e.to_str()),
        Some("gif" | "mp4")
    ) {
        anyhow::bail!(
            "--video {}: the file must end in .gif or .mp4",
            path.display()
        );
    }
    if skip == 0 {
        anyhow::bail!("--video-skip must be at least 1");
    }
    if scale == 0 {
        anyhow::bail!("--video-scale must be at least 1");
    }
    env.set_rendering(true);
    env.reset(Some(0))?;
    let frame = env.render()?.downscale(scale);
    let fps = env.render_fps().unwrap_or(30.0) / skip as f64;
    Ok(probrl_run::video::VideoWriter::create(
        path,
        frame.width,
        frame.height,
        fps,
    )?)
}
