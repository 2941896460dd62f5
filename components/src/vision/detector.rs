//! The multi-scale detector: image pyramid, window scan, cascade evaluation and grouping, all
//! into buffers sized at construction for a largest frame.

use super::cascade::{Cascade, Feature};
use super::group::{FaceBox, Grouper, Rect, round_f32};
use super::image::{FrameLayoutError, LinearResizer, check_layout, integral};

/// OpenCV's `GROUP_EPS` of `detectMultiScale`.
const GROUP_EPS: f64 = 0.2;

/// Largest frame side accepted by [`FaceDetector::new`] (bounds memory).
pub const MAX_FRAME_SIDE: usize = 16384;

/// Parameters of [`FaceDetector::detect`], with OpenCV's `detectMultiScale` defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectParams {
    /// Size ratio of consecutive pyramid levels (> 1; OpenCV's default 1.1).
    pub scale_factor: f64,
    /// A group of raw detections is kept when it has more than this many members (OpenCV's
    /// `minNeighbors`, default 3); 0 returns the raw detections.
    pub min_neighbors: u32,
    /// Smallest face (width, height) searched for; (0, 0) for the cascade's window. Larger
    /// values skip the finest pyramid levels, which cost the most.
    pub min_size: (u32, u32),
    /// Largest face searched for; (0, 0) for the frame size.
    pub max_size: (u32, u32),
    /// Room for raw detections per frame; more are dropped and counted in
    /// [`DetectStats::dropped`].
    pub max_candidates: usize,
}

impl Default for DetectParams {
    fn default() -> Self {
        DetectParams {
            scale_factor: 1.1,
            min_neighbors: 3,
            min_size: (0, 0),
            max_size: (0, 0),
            max_candidates: 2048,
        }
    }
}

/// A detector that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectorConfigError {
    /// `scale_factor` is not a finite number above 1.
    #[error("scale_factor {0} must be a finite number greater than 1")]
    ScaleFactor(f64),
    /// A largest-frame side is 0 or above [`MAX_FRAME_SIDE`].
    #[error("largest frame {width}x{height}: each side must be 1..={MAX_FRAME_SIDE}")]
    FrameSize {
        /// Width asked for.
        width: usize,
        /// Height asked for.
        height: usize,
    },
    /// `max_candidates` is 0.
    #[error("max_candidates must be at least 1")]
    NoCandidates,
}

/// A frame [`FaceDetector::detect`] cannot take (the realtime path's error: small and `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FaceDetectError {
    /// The frame is larger than the detector's buffers.
    #[error("frame {width}x{height} exceeds the detector's largest frame {max_width}x{max_height}")]
    FrameTooLarge {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Largest width.
        max_width: usize,
        /// Largest height.
        max_height: usize,
    },
    /// The buffer does not hold the frame.
    #[error(transparent)]
    Layout(#[from] FrameLayoutError),
    /// [`FaceDetector::classify_window`]: the window does not lie inside the frame.
    #[error("window at ({x}, {y}) does not fit inside the frame")]
    WindowOutside {
        /// Left edge asked for.
        x: usize,
        /// Top edge asked for.
        y: usize,
    },
}

/// The cascade's verdict on one window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowVerdict {
    /// The window's contrast is too low to evaluate (σ ≤ 10 grey levels over the inner area,
    /// OpenCV's rule).
    LowContrast,
    /// Rejected by this stage (0-based).
    Rejected {
        /// The rejecting stage.
        stage: u32,
    },
    /// Passed every stage: a face.
    Accepted,
}

/// What the last [`FaceDetector::detect`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DetectStats {
    /// Pyramid levels scanned.
    pub levels: u32,
    /// Windows evaluated (including those rejected for low contrast).
    pub windows: u64,
    /// Windows that passed stage 0.
    pub passed_stage0: u64,
    /// Raw detections kept (before grouping).
    pub candidates: u32,
    /// Raw detections dropped because `max_candidates` was reached.
    pub dropped: u32,
}

/// A weak classifier's node with the feature's rectangles turned into offsets into the
/// integral image (fixed stride): `sum = I[o0] - I[o1] - I[o2] + I[o3]` from the window origin.
#[derive(Debug, Clone, Copy)]
struct OptNode {
    ofs: [[u32; 4]; 3],
    weight: [f32; 3],
    threshold: f32,
    /// For stumps: the two leaf values; for trees: unused (leaves are in `leaves`).
    left_leaf: f32,
    right_leaf: f32,
    /// For trees: children (> 0 node, <= 0 leaf).
    left: i32,
    right: i32,
}

#[derive(Debug, Clone, Copy)]
struct OptStage {
    first: u32,
    count: u32,
    threshold: f32,
}

#[derive(Debug, Clone, Copy)]
struct OptWeak {
    first_node: u32,
    first_leaf: u32,
}

/// The cascade laid out for evaluation.
#[derive(Debug, Clone)]
struct Compiled {
    width: usize,
    height: usize,
    /// Offsets of the normalisation rectangle (the window less a 1-pixel border).
    norm: [u32; 4],
    norm_area: f64,
    /// Span of the integral image one window touches (for one bounds check per window).
    span: usize,
    stages: Vec<OptStage>,
    /// Stump-based: one node per weak classifier, in stage order.
    stumps: bool,
    nodes: Vec<OptNode>,
    weaks: Vec<OptWeak>,
    leaves: Vec<f32>,
}

fn rect_ofs(x: u32, y: u32, w: u32, h: u32, stride: usize) -> [u32; 4] {
    let s = stride as u32;
    [
        y * s + x,
        y * s + x + w,
        (y + h) * s + x,
        (y + h) * s + x + w,
    ]
}

fn compile(c: &Cascade, stride: usize) -> Compiled {
    let opt = |f: &Feature, threshold: f32| {
        let mut ofs = [[0u32; 4]; 3];
        let mut weight = [0f32; 3];
        for (k, r) in f.rects.iter().enumerate() {
            ofs[k] = rect_ofs(r.x, r.y, r.w, r.h, stride);
            weight[k] = r.weight;
        }
        OptNode {
            ofs,
            weight,
            threshold,
            left_leaf: 0.0,
            right_leaf: 0.0,
            left: 0,
            right: 0,
        }
    };
    let stumps = c.is_stump_based();
    let mut nodes = Vec::with_capacity(c.nodes.len());
    let mut weaks = Vec::with_capacity(c.weaks.len());
    for w in &c.weaks {
        weaks.push(OptWeak {
            first_node: w.first_node,
            first_leaf: w.first_leaf,
        });
        for (i, n) in c.nodes[w.first_node as usize..(w.first_node + w.node_count) as usize]
            .iter()
            .enumerate()
        {
            let mut o = opt(&c.features[n.feature as usize], n.threshold);
            o.left = n.left;
            o.right = n.right;
            if stumps && i == 0 {
                // A stump's left child is a leaf (`-left`), its right child too.
                o.left_leaf = c.leaves[w.first_leaf as usize + (-n.left) as usize];
                o.right_leaf = c.leaves[w.first_leaf as usize + (-n.right) as usize];
            }
            nodes.push(o);
        }
    }
    let (width, height) = (c.width as usize, c.height as usize);
    Compiled {
        width,
        height,
        norm: rect_ofs(1, 1, c.width - 2, c.height - 2, stride),
        norm_area: f64::from((c.width - 2) * (c.height - 2)),
        span: height * stride + width + 1,
        stages: c
            .stages
            .iter()
            .map(|s| OptStage {
                first: s.first,
                count: s.count,
                threshold: s.threshold,
            })
            .collect(),
        stumps,
        nodes,
        weaks,
        leaves: c.leaves.clone(),
    }
}

#[inline(always)]
fn rect_sum(win: &[i32], o: &[u32; 4]) -> i32 {
    win[o[0] as usize]
        .wrapping_sub(win[o[1] as usize])
        .wrapping_sub(win[o[2] as usize])
        .wrapping_add(win[o[3] as usize])
}

/// The feature value as OpenCV computes it: `f32` weighted sum of the rectangle sums, the third
/// only if its weight is not 0.
#[inline(always)]
fn feature_value(win: &[i32], n: &OptNode) -> f32 {
    let mut f = n.weight[0] * rect_sum(win, &n.ofs[0]) as f32
        + n.weight[1] * rect_sum(win, &n.ofs[1]) as f32;
    if n.weight[2] != 0.0 {
        f += n.weight[2] * rect_sum(win, &n.ofs[2]) as f32;
    }
    f
}

impl Compiled {
    /// Evaluates the window whose origin is at `base` in the integral images.
    #[inline]
    fn eval(&self, sum: &[i32], sqsum: &[u32], base: usize) -> WindowVerdict {
        let win = &sum[base..base + self.span];
        let qwin = &sqsum[base..base + self.span];
        let n = &self.norm;
        let s = rect_sum(win, n);
        let q = qwin[n[0] as usize]
            .wrapping_sub(qwin[n[1] as usize])
            .wrapping_sub(qwin[n[2] as usize])
            .wrapping_add(qwin[n[3] as usize]);
        let nf = self.norm_area * f64::from(q) - f64::from(s) * f64::from(s);
        if nf <= 0.0 {
            return WindowVerdict::LowContrast;
        }
        // OpenCV keeps the factor as a float and evaluates only windows with σ > 10.
        let vnf = f64::from((1.0 / nf.sqrt()) as f32);
        // (`nf > 0`, so `vnf` is a positive finite number.)
        if self.norm_area * vnf >= 0.1 {
            return WindowVerdict::LowContrast;
        }
        if self.stumps {
            for (si, st) in self.stages.iter().enumerate() {
                let mut acc = 0f64;
                let nodes = &self.nodes[st.first as usize..(st.first + st.count) as usize];
                for node in nodes {
                    let v = f64::from(feature_value(win, node)) * vnf;
                    acc += f64::from(if v < f64::from(node.threshold) {
                        node.left_leaf
                    } else {
                        node.right_leaf
                    });
                }
                if acc < f64::from(st.threshold) {
                    return WindowVerdict::Rejected { stage: si as u32 };
                }
            }
        } else {
            for (si, st) in self.stages.iter().enumerate() {
                let mut acc = 0f64;
                for w in &self.weaks[st.first as usize..(st.first + st.count) as usize] {
                    let mut idx: i32 = 0;
                    loop {
                        let node = &self.nodes[w.first_node as usize + idx as usize];
                        let v = f64::from(feature_value(win, node)) * vnf;
                        idx = if v < f64::from(node.threshold) {
                            node.left
                        } else {
                            node.right
                        };
                        // The loader checked that children come after their parent.
                        if idx <= 0 {
                            break;
                        }
                    }
                    acc += f64::from(self.leaves[w.first_leaf as usize + (-idx) as usize]);
                }
                if acc < f64::from(st.threshold) {
                    return WindowVerdict::Rejected { stage: si as u32 };
                }
            }
        }
        WindowVerdict::Accepted
    }
}

/// A Viola-Jones face detector over a Haar cascade, evaluated as OpenCV 4's
/// `CascadeClassifier::detectMultiScale` evaluates it, with every buffer allocated by
/// [`FaceDetector::new`]: [`FaceDetector::detect`] allocates nothing.
#[derive(Debug, Clone)]
pub struct FaceDetector {
    cascade: Compiled,
    params: DetectParams,
    max_width: usize,
    max_height: usize,
    /// Row stride of the integral images (`max_width + 1`), fixed so that feature offsets are
    /// computed once.
    istride: usize,
    level: Vec<u8>,
    sum: Vec<i32>,
    sqsum: Vec<u32>,
    resizer: LinearResizer,
    scales: Vec<f32>,
    candidates: Vec<Rect>,
    grouper: Grouper,
    faces: Vec<FaceBox>,
    stats: DetectStats,
}

/// OpenCV's pyramid scales for an image of `w` x `h` and a `win_w` x `win_h` cascade, into
/// `out` (cleared first; it never grows past its capacity).
fn pyramid_scales(
    w: usize,
    h: usize,
    win_w: usize,
    win_h: usize,
    p: &DetectParams,
    out: &mut Vec<f32>,
) {
    out.clear();
    let (max_w, max_h) = match p.max_size {
        (0, _) | (_, 0) => (w as i64, h as i64),
        (mw, mh) => (i64::from(mw), i64::from(mh)),
    };
    let (min_w, min_h) = (i64::from(p.min_size.0), i64::from(p.min_size.1));
    // Every scale whose window fits the image, as OpenCV enumerates them (factor in f64, kept
    // as f32); those within the size limits are used, up to the first one above `max_size`.
    let mut factor = 1.0f64;
    let mut above_max = false;
    let mut nearest: Option<(i64, f32)> = None;
    while (win_w as f64 * factor).round_ties_even() as i64 <= w as i64
        && (win_h as f64 * factor).round_ties_even() as i64 <= h as i64
    {
        let sc = factor as f32;
        let sw = i64::from(round_f32(win_w as f32 * sc));
        let sh = i64::from(round_f32(win_h as f32 * sc));
        let d = (min_w - sw) * (min_w - sw) + (min_h - sh) * (min_h - sh);
        if nearest.is_none_or(|(best, _)| d < best) {
            nearest = Some((d, sc));
        }
        above_max |= sw > max_w || sh > max_h;
        if !above_max && sw >= min_w && sh >= min_h && out.len() < out.capacity() {
            out.push(sc);
        }
        factor *= p.scale_factor;
    }
    // OpenCV: when no scale is within the limits (e.g. min_size == max_size between two
    // scales), the scale whose window is nearest to min_size is used.
    if out.is_empty()
        && let Some((_, sc)) = nearest
        && out.capacity() > 0
    {
        out.push(sc);
    }
}

/// Number of pyramid scales for the largest frame (an upper bound for smaller ones).
fn scale_capacity(w: usize, h: usize, win_w: usize, win_h: usize, scale_factor: f64) -> usize {
    let mut n = 0;
    let mut factor = 1.0f64;
    while (win_w as f64 * factor).round_ties_even() as usize <= w
        && (win_h as f64 * factor).round_ties_even() as usize <= h
    {
        n += 1;
        factor *= scale_factor;
    }
    n.max(1)
}

impl FaceDetector {
    /// A detector for frames up to `max_width` x `max_height` (e.g. 640 x 480). All memory it
    /// uses is allocated here.
    pub fn new(
        cascade: &Cascade,
        max_width: usize,
        max_height: usize,
        params: DetectParams,
    ) -> Result<FaceDetector, DetectorConfigError> {
        if !(params.scale_factor.is_finite() && params.scale_factor > 1.0) {
            return Err(DetectorConfigError::ScaleFactor(params.scale_factor));
        }
        if !(1..=MAX_FRAME_SIDE).contains(&max_width) || !(1..=MAX_FRAME_SIDE).contains(&max_height)
        {
            return Err(DetectorConfigError::FrameSize {
                width: max_width,
                height: max_height,
            });
        }
        if params.max_candidates == 0 {
            return Err(DetectorConfigError::NoCandidates);
        }
        let istride = max_width + 1;
        let compiled = compile(cascade, istride);
        // (h + 1) rows of the integral images: a window at the last origin of the largest
        // level reaches row `max_height`, column `max_width`.
        let irows = max_height + 1;
        let scales = scale_capacity(
            max_width,
            max_height,
            compiled.width,
            compiled.height,
            params.scale_factor,
        );
        Ok(FaceDetector {
            cascade: compiled,
            params,
            max_width,
            max_height,
            istride,
            level: vec![0; max_width * max_height],
            sum: vec![0; istride * irows],
            sqsum: vec![0; istride * irows],
            resizer: LinearResizer::new(max_width, max_height),
            scales: Vec::with_capacity(scales),
            candidates: Vec::with_capacity(params.max_candidates),
            grouper: Grouper::new(params.max_candidates),
            faces: Vec::with_capacity(params.max_candidates),
            stats: DetectStats::default(),
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &DetectParams {
        &self.params
    }

    /// Largest frame (width, height).
    pub fn max_frame(&self) -> (usize, usize) {
        (self.max_width, self.max_height)
    }

    /// What the last [`detect`](Self::detect) did.
    pub fn stats(&self) -> DetectStats {
        self.stats
    }

    /// The raw detections of the last [`detect`](Self::detect), before grouping (neighbors 1).
    pub fn raw_detections(&self) -> impl ExactSizeIterator<Item = FaceBox> + '_ {
        self.candidates.iter().map(|r| FaceBox {
            x: r.x,
            y: r.y,
            width: r.w,
            height: r.h,
            neighbors: 1,
        })
    }

    fn check_frame(
        &self,
        gray: &[u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<(), FaceDetectError> {
        if width > self.max_width || height > self.max_height {
            return Err(FaceDetectError::FrameTooLarge {
                width,
                height,
                max_width: self.max_width,
                max_height: self.max_height,
            });
        }
        check_layout(gray.len(), width, height, width, stride)?;
        Ok(())
    }

    /// Detects faces in an 8-bit grey frame (`width` x `height`, `stride` bytes per row).
    /// Returns the grouped boxes, clipped to the frame. Allocates nothing.
    pub fn detect(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<&[FaceBox], FaceDetectError> {
        self.check_frame(gray, width, height, stride)?;
        self.stats = DetectStats::default();
        self.candidates.clear();
        self.faces.clear();
        let (ww, wh) = (self.cascade.width, self.cascade.height);
        if width < ww || height < wh {
            return Ok(&self.faces);
        }
        let mut scales = std::mem::take(&mut self.scales);
        pyramid_scales(width, height, ww, wh, &self.params, &mut scales);
        for &sc in &scales {
            self.scan_level(gray, width, height, stride, sc);
        }
        self.scales = scales;
        self.stats.candidates = self.candidates.len() as u32;
        self.grouper.group(
            &self.candidates,
            self.params.min_neighbors,
            GROUP_EPS,
            &mut self.faces,
        );
        // OpenCV clips the boxes to the image and drops empty ones.
        let (fw, fh) = (width as i32, height as i32);
        self.faces.retain_mut(|b| {
            let x0 = b.x.max(0);
            let y0 = b.y.max(0);
            let x1 = (b.x + b.width).min(fw);
            let y1 = (b.y + b.height).min(fh);
            b.x = x0;
            b.y = y0;
            b.width = x1 - x0;
            b.height = y1 - y0;
            b.width > 0 && b.height > 0
        });
        Ok(&self.faces)
    }

    /// Builds the pyramid level of scale `sc` and scans it.
    fn scan_level(&mut self, gray: &[u8], width: usize, height: usize, stride: usize, sc: f32) {
        let (ww, wh) = (self.cascade.width, self.cascade.height);
        // OpenCV: sz = round(size / scale) in f32.
        let sw = round_f32(width as f32 / sc).max(0) as usize;
        let sh = round_f32(height as f32 / sc).max(0) as usize;
        let sw = sw.min(self.max_width);
        let sh = sh.min(self.max_height);
        if sw < ww || sh < wh || sw == 0 || sh == 0 {
            return;
        }
        // The level is resized into `level` (stride `max_width`). This cannot fail: `gray`'s
        // layout was checked by `check_frame`, the level is no larger than the frame (scale >= 1)
        // and so no larger than the buffers made for the largest frame.
        if self
            .resizer
            .resize(
                gray,
                width,
                height,
                stride,
                &mut self.level,
                sw,
                sh,
                self.max_width,
            )
            .is_err()
        {
            return;
        }
        integral(
            &self.level,
            sw,
            sh,
            self.max_width,
            &mut self.sum,
            &mut self.sqsum,
            self.istride,
        );
        self.stats.levels += 1;
        let step = if sc >= 2.0 { 1 } else { 2 };
        // Window origins: x + W <= sw, y + H <= sh.
        let nx = sw + 1 - ww;
        let ny = sh + 1 - wh;
        let win_w = round_f32(ww as f32 * sc);
        let win_h = round_f32(wh as f32 * sc);
        let mut y = 0;
        while y < ny {
            let row = y * self.istride;
            let mut x = 0;
            while x < nx {
                let verdict = self.cascade.eval(&self.sum, &self.sqsum, row + x);
                self.stats.windows += 1;
                if verdict == WindowVerdict::Accepted {
                    if self.candidates.len() < self.candidates.capacity() {
                        self.candidates.push(Rect {
                            x: round_f32(x as f32 * sc),
                            y: round_f32(y as f32 * sc),
                            w: win_w,
                            h: win_h,
                        });
                    } else {
                        self.stats.dropped += 1;
                    }
                }
                match verdict {
                    // OpenCV skips the next position after a stage-0 rejection.
                    WindowVerdict::Rejected { stage: 0 } => x += step,
                    WindowVerdict::LowContrast => {}
                    _ => self.stats.passed_stage0 += 1,
                }
                x += step;
            }
            y += step;
        }
    }

    /// Evaluates the cascade on one window of the frame at its own scale (no pyramid): the
    /// window of the cascade's size with its top-left corner at (`x`, `y`). Allocates nothing.
    pub fn classify_window(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        stride: usize,
        x: usize,
        y: usize,
    ) -> Result<WindowVerdict, FaceDetectError> {
        self.check_frame(gray, width, height, stride)?;
        let (ww, wh) = (self.cascade.width, self.cascade.height);
        if x + ww > width || y + wh > height {
            return Err(FaceDetectError::WindowOutside { x, y });
        }
        integral(
            gray,
            width,
            height,
            stride,
            &mut self.sum,
            &mut self.sqsum,
            self.istride,
        );
        Ok(self
            .cascade
            .eval(&self.sum, &self.sqsum, y * self.istride + x))
    }
}
