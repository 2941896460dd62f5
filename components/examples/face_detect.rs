//! Per-frame time of the face detector on a 640x480 RGB frame made from a photograph.
//!
//! ```text
//! cargo run --release -p opros-components --example face_detect -- \
//!     [--cascade FILE] [--rounds R] [--frames N] [--min-size PX] PHOTO.png|jpg
//! ```
//!
//! The photograph is placed on a grey 640x480 frame (cropped to it). Each sample is one frame:
//! RGB→grey conversion and `FaceDetector::detect`. Two settings are measured in the same run,
//! interleaved round by round: OpenCV's defaults (every scale from the cascade's 24x24 window
//! up) and a smallest face of `--min-size` pixels (default 48), which skips the finest levels.
//! It prints the boxes found and, per setting, the median and percentiles of all samples (wall
//! time, and the thread's CPU time from `/proc/thread-self/schedstat`, which a busy machine
//! inflates less), the spread of the per-round medians and the ratio of the medians.

#[allow(dead_code)]
#[path = "../tests/vision/data.rs"]
mod data;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use components::vision::{Cascade, DetectParams, FaceDetector, rgb_to_gray};

const W: usize = 640;
const H: usize = 480;

struct Args {
    cascade: PathBuf,
    photo: PathBuf,
    rounds: usize,
    frames: usize,
    min_size: u32,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        cascade: PathBuf::from(data::HAAR_DIR).join("haarcascade_frontalface_default.xml"),
        photo: PathBuf::new(),
        rounds: 5,
        frames: 20,
        min_size: 48,
    };
    let mut it = std::env::args().skip(1);
    let mut photo = None;
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--cascade" => args.cascade = PathBuf::from(value("--cascade")?),
            "--rounds" => {
                args.rounds = value("--rounds")?
                    .parse()
                    .map_err(|e| format!("--rounds: {e}"))?
            }
            "--frames" => {
                args.frames = value("--frames")?
                    .parse()
                    .map_err(|e| format!("--frames: {e}"))?
            }
            "--min-size" => {
                args.min_size = value("--min-size")?
                    .parse()
                    .map_err(|e| format!("--min-size: {e}"))?
            }
            "-h" | "--help" => {
                return Err(
                    "usage: face_detect [--cascade FILE] [--rounds R] [--frames N] \
                     [--min-size PX] PHOTO"
                        .into(),
                );
            }
            p if photo.is_none() && !p.starts_with("--") => photo = Some(PathBuf::from(p)),
            other => return Err(format!("unexpected argument '{other}'")),
        }
    }
    args.photo = photo.ok_or("no photograph given")?;
    if args.rounds == 0 || args.frames == 0 {
        return Err("--rounds and --frames must be at least 1".into());
    }
    Ok(args)
}

/// The photograph on a grey 640x480 RGB frame, centred and cropped.
fn frame_from(p: &data::Photo) -> Vec<u8> {
    let mut frame = vec![128u8; W * H * 3];
    let rgb: Vec<u8> = match &p.rgb {
        Some(rgb) => rgb.clone(),
        None => p.gray.iter().flat_map(|&g| [g, g, g]).collect(),
    };
    let (cw, ch) = (p.width.min(W), p.height.min(H));
    let (sx, sy) = ((p.width - cw) / 2, (p.height - ch) / 2);
    let (dx, dy) = ((W - cw) / 2, (H - ch) / 2);
    for y in 0..ch {
        let s = ((y + sy) * p.width + sx) * 3;
        let d = ((y + dy) * W + dx) * 3;
        frame[d..d + cw * 3].copy_from_slice(&rgb[s..s + cw * 3]);
    }
    frame
}

/// This thread's CPU time in nanoseconds (Linux `schedstat`), if available.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("face_detect: {e}");
            return ExitCode::from(2);
        }
    };
    let cascade = match Cascade::from_file(&args.cascade) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("face_detect: {e}");
            return ExitCode::FAILURE;
        }
    };
    let photo = match data::load(&args.photo) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("face_detect: {e}");
            return ExitCode::FAILURE;
        }
    };
    let frame = frame_from(&photo);
    let settings = [
        ("defaults (min size 24)", DetectParams::default()),
        (
            "min size",
            DetectParams {
                min_size: (args.min_size, args.min_size),
                ..DetectParams::default()
            },
        ),
    ];
    // The `expect`s below cannot fail: the parameters are OpenCV's defaults (plus a min_size,
    // which is not validated), and every frame is a packed 640x480 one that the buffers were
    // made for.
    let mut detectors: Vec<FaceDetector> = settings
        .iter()
        .map(|(_, p)| FaceDetector::new(&cascade, W, H, *p).expect("valid parameters"))
        .collect();
    let mut gray = vec![0u8; W * H];
    let mut samples = vec![Vec::new(); settings.len()];
    let mut cpu_samples = vec![Vec::new(); settings.len()];
    let mut round_medians = vec![Vec::new(); settings.len()];
    // One frame per setting first, for the boxes (and to touch every buffer once).
    for (i, det) in detectors.iter_mut().enumerate() {
        rgb_to_gray(&frame, W, H, W * 3, &mut gray, W).expect("packed frame");
        let faces = det.detect(&gray, W, H, W).expect("frame fits").to_vec();
        println!(
            "{}: {} levels, {} windows ({} past stage 0), {} raw detections, faces {:?}",
            settings[i].0,
            det.stats().levels,
            det.stats().windows,
            det.stats().passed_stage0,
            det.stats().candidates,
            faces
        );
    }
    for _ in 0..args.rounds {
        for (i, det) in detectors.iter_mut().enumerate() {
            let mut this_round = Vec::with_capacity(args.frames);
            for _ in 0..args.frames {
                let c0 = thread_cpu_ns();
                let t0 = Instant::now();
                rgb_to_gray(&frame, W, H, W * 3, &mut gray, W).expect("packed frame");
                let n = det.detect(&gray, W, H, W).expect("frame fits").len();
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                if let (Some(c0), Some(c1)) = (c0, thread_cpu_ns()) {
                    cpu_samples[i].push((c1 - c0) as f64 / 1e6);
                }
                std::hint::black_box(n);
                this_round.push(ms);
            }
            this_round.sort_by(f64::total_cmp);
            round_medians[i].push(percentile(&this_round, 0.5));
            samples[i].extend(this_round);
        }
    }
    println!(
        "{} at {W}x{H}, {} rounds x {} frames per setting, interleaved:",
        args.photo.display(),
        args.rounds,
        args.frames
    );
    let mut medians = Vec::new();
    for (i, s) in samples.iter_mut().enumerate() {
        s.sort_by(f64::total_cmp);
        let rm = &mut round_medians[i];
        rm.sort_by(f64::total_cmp);
        let med = percentile(s, 0.5);
        medians.push(med);
        println!(
            "  {:<24} median {:7.2} ms  p10 {:7.2}  p90 {:7.2}  max {:7.2}  round medians {:.2}..{:.2} ms ({:.3}x)",
            settings[i].0,
            med,
            percentile(s, 0.1),
            percentile(s, 0.9),
            s[s.len() - 1],
            rm[0],
            rm[rm.len() - 1],
            rm[rm.len() - 1] / rm[0]
        );
        let c = &mut cpu_samples[i];
        if !c.is_empty() {
            c.sort_by(f64::total_cmp);
            println!(
                "  {:<24} thread CPU median {:7.2} ms  p10 {:7.2}  p90 {:7.2}",
                "",
                percentile(c, 0.5),
                percentile(c, 0.1),
                percentile(c, 0.9)
            );
        }
    }
    println!(
        "  min size {} / defaults: {:.3}x the median time",
        args.min_size,
        medians[1] / medians[0]
    );
    ExitCode::SUCCESS
}
