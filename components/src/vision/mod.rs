//! Face detection: Viola-Jones over OpenCV's Haar cascades, evaluated as OpenCV 4's
//! `CascadeClassifier::detectMultiScale` evaluates them, with no allocation after
//! construction so that it can run in a component's `on_execute` on a realtime executor.
//!
//! ```no_run
//! use components::vision::{Cascade, DetectParams, FaceDetector, rgb_to_gray};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let cascade = Cascade::from_file(
//!     "/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml",
//! )?;
//! let mut detector = FaceDetector::new(&cascade, 640, 480, DetectParams::default())?;
//! let mut gray = vec![0u8; 640 * 480];
//! # let rgb = vec![0u8; 640 * 480 * 3];
//! // Per frame (no allocation):
//! rgb_to_gray(&rgb, 640, 480, 640 * 3, &mut gray, 640)?;
//! for face in detector.detect(&gray, 640, 480, 640)? {
//!     println!("face at ({}, {}), {}x{}", face.x, face.y, face.width, face.height);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! # The algorithm
//!
//! A cascade ([`Cascade`], loaded from OpenCV's XML with quick-xml) is a sequence of boosted
//! stages; each stage sums the votes of weak classifiers (stumps or small trees) over Haar
//! features, weighted sums of 2 or 3 rectangle sums in a 24x24 window (for the frontal-face
//! cascades). A window is a face when it passes every stage; most windows are rejected by the
//! first one or two.
//!
//! [`FaceDetector::detect`] does what `detectMultiScale(gray, scaleFactor, minNeighbors,
//! 0, minSize, maxSize)` does:
//!
//! 1. **Scales**: factor 1, 1.1, 1.1², … (`f64`, kept as `f32`) while the scaled window fits the
//!    frame; those within `min_size`..`max_size` are used (and if none is, the one nearest to
//!    `min_size`).
//! 2. **Pyramid**: the image is scaled, not the features: the frame is resized to
//!    `round(size / scale)` with OpenCV's bit-exact bilinear resize (`INTER_LINEAR_EXACT`: 8-bit
//!    fixed-point weights, 16-bit intermediate rows; [`LinearResizer`]), then integral and
//!    squared integral images are built.
//! 3. **Scan**: window origins every 2 pixels below scale 2, every pixel from scale 2 up, in both
//!    directions; after a window rejected by stage 0 the next position of the row is skipped
//!    (OpenCV's `if (result == 0) x += yStep`).
//! 4. **Normalisation**: over the window less a 1-pixel border (22x22), `nf = area·Σp² − (Σp)²`;
//!    windows with `area / sqrt(nf) ≥ 0.1` (σ ≤ 10 grey levels) are not evaluated. A feature's
//!    value is its `f32` weighted rectangle sum times `1/sqrt(nf)` (an `f32` kept in an `f64`).
//! 5. **Stages**: a node goes left when `value < threshold`; a stage's `f64` sum of leaf values
//!    must not be below its threshold (stored minus `1e-5`, as OpenCV stores it).
//! 6. **Candidates** `(round(x·s), round(y·s), round(24·s), round(24·s))` are grouped as
//!    `groupRectangles(rects, minNeighbors, 0.2)` groups them (similar edges within 20 %, mean
//!    box, groups of at most `min_neighbors` dropped, small groups inside strong ones dropped;
//!    `min_neighbors` 0 returns the raw candidates), then clipped to the frame.
//!
//! Every rounding follows OpenCV's (round half to even as `cvRound`, `f32` where OpenCV uses
//! `float`), so the results are OpenCV's, not approximately: on all 23 PNG photographs
//! scikit-image 0.26 ships, the raw candidates (minNeighbors 0) and the grouped boxes
//! (minNeighbors 3, with their neighbour counts) equal those of OpenCV 4.12.0 (the tests
//! compare them with `components/tests/vision/opencv_reference.txt`): the astronaut's face is
//! OpenCV's (177, 66, 95, 95) from 40 detections, and the stump cascade (`default`, `alt`) and
//! the tree cascade (`alt2`) agree alike. [`rgb_to_gray`] is OpenCV's `COLOR_RGB2GRAY`
//! (`(9798 R + 19235 G + 3735 B + 16384) >> 15`).
//!
//! # What differs from OpenCV
//!
//! * Not supported, refused when loading with file:line:column: LBP and HOG cascades,
//!   tilted (45°) Haar features (the eye-glasses, body, smile and plate cascades use them), the
//!   old `opencv-haar-classifier` format. The frontal-face (`default`, `alt`, `alt2`,
//!   `alt_tree`), profile-face, eye and cat-face cascades load.
//! * Single-threaded (OpenCV splits the scan into stripes over threads; the set of detections
//!   is the same, their order is fixed here: by scale, row, column), no OpenCL, no mask.
//! * Input is 8-bit grey with a stride; [`rgb_to_gray`] converts the camera's RGB24.
//! * Raw candidates per frame are bounded ([`DetectParams::max_candidates`], 2048 by default;
//!   OpenCV's real photographs give 0–102): more are dropped and counted in
//!   [`DetectStats::dropped`], never silently.
//! * JPEG decoding is not part of the detector; the tests decode with zune-jpeg, whose output
//!   differs from libjpeg-turbo's by a grey level here and there, which moves a few raw
//!   candidates on one of the three JPEG samples (retina) but none of the grouped boxes.
//!
//! # Realtime use
//!
//! [`FaceDetector::new`] allocates every buffer for a largest frame: the pyramid level, the two
//! integral images (`(w+1)·(h+1)` entries each, 2.5 MB for 640x480), the resizer's rows and
//! taps, the candidate and grouping arrays. [`FaceDetector::detect`],
//! [`FaceDetector::classify_window`] and [`rgb_to_gray`] then allocate nothing, take no lock and
//! make no system call (a counting-allocator test runs them on a 640x480 frame); errors on the
//! hot path are small `Copy` enums ([`FaceDetectError`]).
//!
//! # Speed
//!
//! Per-frame time (RGB→grey and detection) on a 640x480 frame holding scikit-image's astronaut
//! photograph (the cost is nearly all cascade evaluation over the finest pyramid levels: 32
//! levels, 431 192 windows, 41 % of them past stage 0). Measured with `cargo run
//! --release -p opros-components --example face_detect` under `chrt -f 10`, on the project's
//! 2-vCPU development VM while other builds kept its load average near 9, interleaved in five
//! pairs with OpenCV 4.12.0 (opencv-python-headless, `cv2.setNumThreads(1)`, same frame,
//! `cvtColor` + `detectMultiScale(gray, 1.1, 3)`, `components/examples/face_detect_opencv.py`):
//!
//! | | median of the 5 runs' medians | spread of the run medians |
//! |---|---|---|
//! | this detector, defaults | 94 ms | 90–135 ms |
//! | this detector, `min_size` 48x48 | 51 ms | 50–54 ms |
//! | OpenCV 4.12, one thread | 204 ms | 199–210 ms |
//!
//! Within each pair this detector took 0.45–0.66x OpenCV's time (median 0.46x); `min_size` 48
//! took 0.40–0.56x the time of the defaults in the same run (median 0.55x). The VM's speed
//! varied between runs (this detector's defaults came out near 90 ms in three runs and
//! 120–135 ms in two), hence the spreads: the ratios are the robust figures. Both find the same
//! two boxes on this frame (the face, from 47 detections, and a false one from 4 right of it).

mod cascade;
mod detector;
mod group;
mod image;
mod xml;

pub use cascade::{Cascade, CascadeError};
pub use detector::{
    DetectParams, DetectStats, DetectorConfigError, FaceDetectError, FaceDetector, MAX_FRAME_SIDE,
    WindowVerdict,
};
pub use group::FaceBox;
pub use image::{FrameLayoutError, LinearResizer, ResizeError, rgb_to_gray};

#[cfg(test)]
mod tests;
