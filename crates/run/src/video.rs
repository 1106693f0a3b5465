//! Videos of episodes, written frame by frame: animated GIFs in pure Rust (the `gif`
//! crate), and MP4 (H.264) through `ffmpeg` — what `probrl eval --video` and training's
//! `--video-every` write.
//!
//! GIF: each frame after the first stores only the rectangle that changed (the rest is
//! kept from the frame before), with its exact palette when it has at most 256 colours
//! (every classic control frame), else quantised (NeuQuant) to 256.
//!
//! MP4: the frames go as raw RGB to an `ffmpeg` process (Debian's `ffmpeg` package:
//! the encoder Gymnasium's `RecordVideo` uses too, through moviepy), encoded with
//! libx264 in `yuv420p`, which every player reads. A codec linked into probrl would add
//! a C codec build to every build for what only some runs write.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::RunError;

/// An animated GIF being written.
pub struct GifWriter {
    encoder: gif::Encoder<BufWriter<File>>,
    path: PathBuf,
    width: u16,
    height: u16,
    /// Frame delay in hundredths of a second.
    delay: u16,
    frames: usize,
    /// The last frame written, to store only what changes.
    previous: Vec<u8>,
}

impl std::fmt::Debug for GifWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GifWriter")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl GifWriter {
    /// A looping GIF of `width × height` frames shown `fps` per second at `path`.
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self, RunError> {
        let bad = |m: String| RunError::corrupt(path, m);
        let (w, h) = (
            u16::try_from(width)
                .map_err(|_| bad(format!("a GIF is at most 65,535 wide, not {width}")))?,
            u16::try_from(height)
                .map_err(|_| bad(format!("a GIF is at most 65,535 high, not {height}")))?,
        );
        prepare(path, usize::from(w), usize::from(h), fps)?;
        let file = File::create(path).map_err(|e| RunError::io(path, e))?;
        let mut encoder =
            gif::Encoder::new(BufWriter::new(file), w, h, &[]).map_err(|e| bad(e.to_string()))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| bad(e.to_string()))?;
        Ok(Self {
            encoder,
            path: path.to_path_buf(),
            width: w,
            height: h,
            delay: (100.0 / fps).round().clamp(2.0, 65_535.0) as u16,
            frames: 0,
            previous: Vec::new(),
        })
    }

    /// Appends one frame (`height × width × 3` RGB bytes, row by row).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), RunError> {
        let expected = usize::from(self.width) * usize::from(self.height) * 3;
        if rgb.len() != expected {
            return Err(RunError::corrupt(
                &self.path,
                format!("a frame of {} bytes where {expected} are needed", rgb.len()),
            ));
        }
        let (w, h) = (usize::from(self.width), usize::from(self.height));
        // The rectangle that changed since the last frame (all of the first).
        let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
        if self.previous.len() == rgb.len() {
            for y in 0..h {
                for x in 0..w {
                    let i = (y * w + x) * 3;
                    if rgb[i..i + 3] != self.previous[i..i + 3] {
                        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
                    }
                }
            }
            if x0 >= x1 {
                // Nothing changed: one unchanged pixel, shown for the frame's time.
                (x0, y0, x1, y1) = (0, 0, 1, 1);
            }
        } else {
            (x0, y0, x1, y1) = (0, 0, w, h);
        }
        let mut part = Vec::with_capacity((x1 - x0) * (y1 - y0) * 3);
        for y in y0..y1 {
            part.extend_from_slice(&rgb[(y * w + x0) * 3..(y * w + x1) * 3]);
        }
        let (pw, ph) = ((x1 - x0) as u16, (y1 - y0) as u16);
        let mut frame = exact_palette(pw, ph, &part)
            .unwrap_or_else(|| gif::Frame::from_rgb_speed(pw, ph, &part, 10));
        frame.left = x0 as u16;
        frame.top = y0 as u16;
        frame.dispose = gif::DisposalMethod::Keep;
        frame.delay = self.delay;
        self.previous.clear();
        self.previous.extend_from_slice(rgb);
        self.encoder
            .write_frame(&frame)
            .map_err(|e| RunError::corrupt(&self.path, e.to_string()))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Finishes the file.
    pub fn finish(self) -> Result<PathBuf, RunError> {
        let path = self.path.clone();
        let mut out = self
            .encoder
            .into_inner()
            .map_err(|e| RunError::io(&path, std::io::Error::other(e.to_string())))?;
        std::io::Write::flush(&mut out).map_err(|e| RunError::io(&path, e))?;
        Ok(path)
    }
}

/// Checks a video's frame size and rate, and makes the directory it goes in.
fn prepare(path: &Path, width: usize, height: usize, fps: f64) -> Result<(), RunError> {
    if width == 0 || height == 0 {
        return Err(RunError::corrupt(path, "an empty frame"));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(RunError::corrupt(
            path,
            format!("frames per second must be positive, not {fps}"),
        ));
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| RunError::io(parent, e))?;
    }
    Ok(())
}

/// An MP4 being written by an `ffmpeg` child process.
pub struct Mp4Writer {
    child: std::process::Child,
    path: PathBuf,
    frame_bytes: usize,
    frames: usize,
}

impl std::fmt::Debug for Mp4Writer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4Writer")
            .field("path", &self.path)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl Mp4Writer {
    /// An H.264 MP4 of `width × height` frames at `fps` at `path`; an error naming the
    /// package where `ffmpeg` is not on `PATH`.
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self, RunError> {
        let bad = |m: String| RunError::corrupt(path, m);
        prepare(path, width, height, fps)?;
        let child = std::process::Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo"])
            .args(["-pix_fmt", "rgb24", "-s", &format!("{width}x{height}")])
            .args(["-r", &format!("{fps}"), "-i", "-", "-an", "-c:v", "libx264"])
            // yuv420p needs even sides: pad an odd one by a pixel.
            .args([
                "-vf",
                "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                "-pix_fmt",
                "yuv420p",
            ])
            .args(["-movflags", "+faststart"])
            .arg(path)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| {
                bad(format!(
                    "writing MP4 needs ffmpeg on PATH (Debian: apt-get install ffmpeg), or name \
                     a .gif: {e}"
                ))
            })?;
        Ok(Self {
            child,
            path: path.to_path_buf(),
            frame_bytes: width * height * 3,
            frames: 0,
        })
    }

    /// Appends one frame (`height × width × 3` RGB bytes, row by row).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), RunError> {
        if rgb.len() != self.frame_bytes {
            return Err(RunError::corrupt(
                &self.path,
                format!(
                    "a frame of {} bytes where {} are needed",
                    rgb.len(),
                    self.frame_bytes
                ),
            ));
        }
        let stdin = self
            .child
            .stdin
            .as_mut()
            .ok_or_else(|| RunError::corrupt(&self.path, "ffmpeg's input is closed"))?;
        std::io::Write::write_all(stdin, rgb)
            .map_err(|e| RunError::corrupt(&self.path, format!("ffmpeg stopped reading: {e}")))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Closes ffmpeg's input and waits for it to write the file.
    pub fn finish(mut self) -> Result<PathBuf, RunError> {
        drop(self.child.stdin.take());
        let out = self
            .child
            .wait_with_output()
            .map_err(|e| RunError::io(&self.path, e))?;
        if !out.status.success() {
            return Err(RunError::corrupt(
                &self.path,
                format!(
                    "ffmpeg failed: {}",
                    String::from_utf8_lossy(&out.stderr).trim()
                ),
            ));
        }
        Ok(self.path)
    }
}

/// A video being written, its format from the file name: `.gif` or `.mp4`.
#[derive(Debug)]
pub enum VideoWriter {
    /// An animated GIF.
    Gif(GifWriter),
    /// An H.264 MP4 (through ffmpeg).
    Mp4(Mp4Writer),
}

impl VideoWriter {
    /// The writer `path`'s extension names; an error for any other.
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self, RunError> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("gif") => Ok(Self::Gif(GifWriter::create(path, width, height, fps)?)),
            Some("mp4") => Ok(Self::Mp4(Mp4Writer::create(path, width, height, fps)?)),
            _ => Err(RunError::corrupt(
                path,
                "a video file must end in .gif or .mp4",
            )),
        }
    }

    /// Appends one frame (`height × width × 3` RGB bytes, row by row).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), RunError> {
        match self {
            Self::Gif(w) => w.push(rgb),
            Self::Mp4(w) => w.push(rgb),
        }
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        match self {
            Self::Gif(w) => w.frames(),
            Self::Mp4(w) => w.frames(),
        }
    }

    /// Finishes the file.
    pub fn finish(self) -> Result<PathBuf, RunError> {
        match self {
            Self::Gif(w) => w.finish(),
            Self::Mp4(w) => w.finish(),
        }
    }
}

/// The frame with its exact palette, when it has at most 256 colours.
fn exact_palette(width: u16, height: u16, rgb: &[u8]) -> Option<gif::Frame<'static>> {
    let mut index: HashMap<[u8; 3], u8> = HashMap::new();
    let mut palette = Vec::new();
    let mut buffer = Vec::with_capacity(rgb.len() / 3);
    for p in rgb.chunks_exact(3) {
        let key = [p[0], p[1], p[2]];
        let i = match index.get(&key) {
            Some(&i) => i,
            None => {
                let i = u8::try_from(index.len()).ok()?;
                index.insert(key, i);
                palette.extend_from_slice(&key);
                i
            }
        };
        buffer.push(i);
    }
    Some(gif::Frame::from_palette_pixels(
        width, height, buffer, palette, None,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether `ffmpeg` runs here (the MP4 test says so and skips where it does not).
    fn ffmpeg() -> bool {
        std::process::Command::new("ffmpeg")
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    }

    #[test]
    fn an_mp4_holds_its_frames() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        if !ffmpeg() {
            eprintln!("skipped: no ffmpeg on PATH");
            assert!(VideoWriter::create(&path, 4, 2, 25.0).is_err());
            return;
        }
        let mut video = VideoWriter::create(&path, 64, 48, 25.0).unwrap();
        for i in 0..10u8 {
            video.push(&vec![i * 20; 64 * 48 * 3]).unwrap();
        }
        assert!(video.push(&[0; 5]).is_err(), "a frame of the wrong size");
        assert_eq!(video.frames(), 10);
        video.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[4..8], b"ftyp", "an MP4 file");
        // ffprobe counts the frames the file holds.
        let probe = std::process::Command::new("ffprobe")
            .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
            .args([
                "-show_entries",
                "stream=nb_read_frames,width,height",
                "-of",
                "csv=p=0",
            ])
            .arg(&path)
            .output()
            .unwrap();
        assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), "64,48,10");
        assert!(VideoWriter::create(&dir.path().join("clip.avi"), 4, 2, 25.0).is_err());
    }

    #[test]
    fn frames_come_back_from_the_file_with_their_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v").join("clip.gif");
        let mut gif = GifWriter::create(&path, 4, 2, 25.0).unwrap();
        let a: Vec<u8> = (0..8)
            .flat_map(|i| [i as u8 * 30, 255 - i as u8, 7])
            .collect();
        let b = vec![200u8; 24];
        gif.push(&a).unwrap();
        gif.push(&b).unwrap();
        gif.push(&b).unwrap();
        // One pixel changes: the frame stores a 1×1 rectangle at (1, 1).
        let mut c = b.clone();
        c[15..18].copy_from_slice(&[1, 2, 3]);
        gif.push(&c).unwrap();
        assert!(gif.push(&[0; 5]).is_err(), "a frame of the wrong size");
        assert_eq!(gif.frames(), 4);
        gif.finish().unwrap();
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = options.read_info(File::open(&path).unwrap()).unwrap();
        // Compose the stored rectangles as a viewer does (each kept on the last).
        let mut canvas = vec![0u8; 4 * 2 * 3];
        let mut frames = Vec::new();
        while let Some(frame) = decoder.read_next_frame().unwrap() {
            assert_eq!(frame.delay, 4);
            for y in 0..usize::from(frame.height) {
                for x in 0..usize::from(frame.width) {
                    let src = (y * usize::from(frame.width) + x) * 4;
                    let dst = ((y + usize::from(frame.top)) * 4 + x + usize::from(frame.left)) * 3;
                    canvas[dst..dst + 3].copy_from_slice(&frame.buffer[src..src + 3]);
                }
            }
            frames.push(canvas.clone());
        }
        assert_eq!(frames, vec![a.clone(), b.clone(), b.clone(), c]);
    }

    #[test]
    fn bad_sizes_and_rates_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.gif");
        assert!(GifWriter::create(&p, 0, 10, 30.0).is_err());
        assert!(GifWriter::create(&p, 70_000, 10, 30.0).is_err());
        assert!(GifWriter::create(&p, 10, 10, 0.0).is_err());
    }
}
