//! Face detection: Viola-Jones over OpenCV's Haar cascades, evaluated as OpenCV 4's
//! `CascadeClassifier::detectMultiScale` evaluates them, allocation-free after construction so
//! that it can run in a component's `on_execute` on a realtime executor.
//!
//! (Documentation of the algorithm, what matches OpenCV and the measured speed follows in the
//! next revision.)

mod cascade;
mod detector;
mod group;
mod image;
mod xml;

pub use cascade::{Cascade, CascadeError};
pub use detector::{
    DetectParams, DetectStats, DetectorConfigError, FaceBox, FaceDetectError, FaceDetector,
    MAX_FRAME_SIDE, WindowVerdict,
};
pub use image::{FrameLayoutError, LinearResizer, ResizeError, rgb_to_gray};

#[cfg(test)]
mod tests;
