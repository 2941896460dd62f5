//! Image operations of the detector, written by hand because they run on the realtime path
//! into preallocated buffers and must round exactly as OpenCV does:
//!
//! * [`rgb_to_gray`]: OpenCV 4's 8-bit `COLOR_RGB2GRAY` (15-bit fixed point, rounded).
//! * [`LinearResizer`]: OpenCV's `resize(..., INTER_LINEAR_EXACT)` for 8-bit single-channel
//!   images (8-bit fixed-point coefficients, 16-bit intermediate rows, rounding at the end),
//!   which `CascadeClassifier` uses for its image pyramid.
//! * [`integral`]: the sum and squared-sum integral images (`i32` and wrapping `u32`, as
//!   OpenCV's `CV_32S` tables; a rectangle's four-corner difference is exact as long as the true
//!   sum fits, which a window's does).

/// RGB→grey weights of ITU-R BT.601 (0.299, 0.587, 0.114) in 15-bit fixed point, as OpenCV 4's
/// `cvtColor` uses them for 8-bit images (they add up to `1 << 15`).
const R2Y: u32 = 9798;
const G2Y: u32 = 19235;
const B2Y: u32 = 3735;
const Y_SHIFT: u32 = 15;

/// A frame buffer that does not hold the frame its dimensions describe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameLayoutError {
    /// The row stride is shorter than a row.
    #[error("stride {stride} bytes is shorter than a row of {row} bytes")]
    StrideTooSmall {
        /// The stride given.
        stride: usize,
        /// Bytes in one row.
        row: usize,
    },
    /// The buffer ends before the last row.
    #[error("the buffer holds {len} bytes; {width}x{height} at this stride needs {needed}")]
    BufferTooSmall {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        len: usize,
    },
}

/// Checks that `len` bytes hold `height` rows of `row` bytes `stride` apart.
pub(crate) fn check_layout(
    len: usize,
    width: usize,
    height: usize,
    row: usize,
    stride: usize,
) -> Result<(), FrameLayoutError> {
    if stride < row {
        return Err(FrameLayoutError::StrideTooSmall { stride, row });
    }
    if height == 0 || width == 0 {
        return Ok(());
    }
    let needed = (height - 1)
        .checked_mul(stride)
        .and_then(|n| n.checked_add(row))
        .unwrap_or(usize::MAX);
    if len < needed {
        return Err(FrameLayoutError::BufferTooSmall {
            width,
            height,
            needed,
            len,
        });
    }
    Ok(())
}

/// Converts an RGB24 frame (`rgb_stride` bytes per row) into 8-bit grey (`gray_stride` bytes
/// per row) with OpenCV 4's `COLOR_RGB2GRAY` rounding:
/// `(9798 R + 19235 G + 3735 B + 16384) >> 15`.
/// Allocates nothing.
pub fn rgb_to_gray(
    rgb: &[u8],
    width: usize,
    height: usize,
    rgb_stride: usize,
    gray: &mut [u8],
    gray_stride: usize,
) -> Result<(), FrameLayoutError> {
    check_layout(rgb.len(), width, height, width * 3, rgb_stride)?;
    check_layout(gray.len(), width, height, width, gray_stride)?;
    if width == 0 {
        return Ok(());
    }
    for y in 0..height {
        let src = &rgb[y * rgb_stride..y * rgb_stride + width * 3];
        let dst = &mut gray[y * gray_stride..y * gray_stride + width];
        for (d, px) in dst.iter_mut().zip(src.chunks_exact(3)) {
            let v = u32::from(px[0]) * R2Y
                + u32::from(px[1]) * G2Y
                + u32::from(px[2]) * B2Y
                + (1 << (Y_SHIFT - 1));
            *d = (v >> Y_SHIFT) as u8;
        }
    }
    Ok(())
}

/// One output coordinate of a linear resize: source index and the two 8-bit fixed-point
/// weights (they add up to 256).
#[derive(Debug, Clone, Copy, Default)]
struct Tap {
    ofs: u32,
    c0: u16,
    c1: u16,
}

/// The taps of one axis and the range of output indices that interpolate; outputs before
/// `min` take the first source sample, from `max` on the last.
fn axis_taps(inv_scale: f64, src: usize, dst: usize, taps: &mut [Tap]) -> (usize, usize) {
    // OpenCV: scale = 1 / inv_scale in double, fval = scale * (d + 0.5) - 0.5.
    let scale = 1.0 / inv_scale;
    let mut min = 0;
    let mut max = dst;
    for (d, tap) in taps.iter_mut().enumerate().take(dst) {
        let f = scale * (d as f64 + 0.5) - 0.5;
        let fl = f.floor();
        if fl >= 0.0 && src > 1 {
            let i = fl as usize;
            if i < src - 1 {
                let c1 = ((f - fl) * 256.0).round_ties_even() as u16;
                *tap = Tap {
                    ofs: i as u32,
                    c0: 256 - c1,
                    c1,
                };
            } else {
                *tap = Tap {
                    ofs: (src - 1) as u32,
                    c0: 256,
                    c1: 0,
                };
                max = max.min(d);
            }
        } else {
            *tap = Tap {
                ofs: 0,
                c0: 256,
                c1: 0,
            };
            min = min.max(d + 1);
        }
    }
    (min, max.max(min))
}

/// OpenCV's bit-exact bilinear resize (`INTER_LINEAR_EXACT`) of 8-bit grey images, into
/// buffers allocated once for a largest output size.
#[derive(Debug, Clone)]
pub struct LinearResizer {
    max_width: usize,
    max_height: usize,
    xtaps: Vec<Tap>,
    ytaps: Vec<Tap>,
    /// Two horizontally resized source rows (8 fractional bits) and which rows they hold.
    rows: [Vec<u16>; 2],
    row_of: [usize; 2],
}

/// A resize that does not fit the resizer or the buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ResizeError {
    /// The output is larger than the resizer was made for.
    #[error("output {width}x{height} exceeds the resizer's {max_width}x{max_height}")]
    TooLarge {
        /// Output width.
        width: usize,
        /// Output height.
        height: usize,
        /// Largest width.
        max_width: usize,
        /// Largest height.
        max_height: usize,
    },
    /// A zero-sized image.
    #[error("an image of zero width or height")]
    Empty,
    /// A buffer does not hold its image.
    #[error(transparent)]
    Layout(#[from] FrameLayoutError),
}

impl LinearResizer {
    /// A resizer for outputs up to `max_width` x `max_height` (any input size).
    pub fn new(max_width: usize, max_height: usize) -> LinearResizer {
        LinearResizer {
            max_width,
            max_height,
            xtaps: vec![Tap::default(); max_width],
            ytaps: vec![Tap::default(); max_height],
            rows: [vec![0; max_width], vec![0; max_width]],
            row_of: [usize::MAX; 2],
        }
    }

    /// Resizes `src` (`sw` x `sh`, `sstride` bytes per row) to `dst` (`dw` x `dh`, `dstride`).
    /// Allocates nothing.
    #[allow(clippy::too_many_arguments)]
    pub fn resize(
        &mut self,
        src: &[u8],
        sw: usize,
        sh: usize,
        sstride: usize,
        dst: &mut [u8],
        dw: usize,
        dh: usize,
        dstride: usize,
    ) -> Result<(), ResizeError> {
        if sw == 0 || sh == 0 || dw == 0 || dh == 0 {
            return Err(ResizeError::Empty);
        }
        if dw > self.max_width || dh > self.max_height {
            return Err(ResizeError::TooLarge {
                width: dw,
                height: dh,
                max_width: self.max_width,
                max_height: self.max_height,
            });
        }
        check_layout(src.len(), sw, sh, sw, sstride)?;
        check_layout(dst.len(), dw, dh, dw, dstride)?;
        if sw == dw && sh == dh {
            for y in 0..sh {
                dst[y * dstride..y * dstride + dw]
                    .copy_from_slice(&src[y * sstride..y * sstride + sw]);
            }
            return Ok(());
        }
        // OpenCV derives the scales from the sizes: inv_scale = dst / src.
        let (xmin, xmax) = axis_taps(dw as f64 / sw as f64, sw, dw, &mut self.xtaps);
        let (ymin, ymax) = axis_taps(dh as f64 / sh as f64, sh, dh, &mut self.ytaps);
        self.row_of = [usize::MAX; 2];
        for dy in 0..dh {
            let out = &mut dst[dy * dstride..dy * dstride + dw];
            if dy < ymin || dy >= ymax {
                // Outside the interpolated rows: the first or last source row, rounded.
                let sy = if dy < ymin { 0 } else { sh - 1 };
                let slot = self.hrow(src, sstride, sw, dw, xmin, xmax, sy);
                for (o, &h) in out.iter_mut().zip(&self.rows[slot][..dw]) {
                    *o = ((u32::from(h) + 128) >> 8) as u8;
                }
            } else {
                let t = self.ytaps[dy];
                let sy = t.ofs as usize;
                let s0 = self.hrow(src, sstride, sw, dw, xmin, xmax, sy);
                let s1 = self.hrow(src, sstride, sw, dw, xmin, xmax, sy + 1);
                let (c0, c1) = (u32::from(t.c0), u32::from(t.c1));
                let (r0, r1) = (&self.rows[s0][..dw], &self.rows[s1][..dw]);
                for ((o, &a), &b) in out.iter_mut().zip(r0).zip(r1) {
                    let v = (u32::from(a) * c0 + u32::from(b) * c1 + (1 << 15)) >> 16;
                    *o = v.min(255) as u8;
                }
            }
        }
        Ok(())
    }

    /// Makes source row `sy`, resized horizontally, available in one of the two row buffers
    /// (computing it only if neither holds it) and returns which. The other buffer is kept, so
    /// that rows `sy` and `sy + 1` can be held together.
    #[allow(clippy::too_many_arguments)]
    fn hrow(
        &mut self,
        src: &[u8],
        sstride: usize,
        sw: usize,
        dw: usize,
        xmin: usize,
        xmax: usize,
        sy: usize,
    ) -> usize {
        if let Some(slot) = self.row_of.iter().position(|&r| r == sy) {
            return slot;
        }
        // Keep the buffer holding row `sy - 1` (asked for just before, as the first row of the
        // pair `sy - 1, sy`), replace the other.
        let slot = if self.row_of[0] == sy.wrapping_sub(1) {
            1
        } else {
            0
        };
        let row = &src[sy * sstride..sy * sstride + sw];
        let buf = &mut self.rows[slot][..dw];
        let first = u16::from(row[0]) << 8;
        for b in &mut buf[..xmin] {
            *b = first;
        }
        for (b, t) in buf[xmin..xmax].iter_mut().zip(&self.xtaps[xmin..xmax]) {
            let i = t.ofs as usize;
            *b = u16::from(row[i]) * t.c0 + u16::from(row[i + 1]) * t.c1;
        }
        if xmax < dw {
            let last = u16::from(row[self.xtaps[dw - 1].ofs as usize]) << 8;
            for b in &mut buf[xmax..] {
                *b = last;
            }
        }
        self.row_of[slot] = sy;
        slot
    }
}

/// Integral images of `src` (`w` x `h`, `stride` bytes per row) into `sum` and `sqsum`, both
/// `(h + 1)` rows of `istride >= w + 1` entries: entry `(y, x)` is the sum over the pixels
/// above and left of it. The squared sums wrap (as OpenCV's `CV_32S` squared integral does).
pub(crate) fn integral(
    src: &[u8],
    w: usize,
    h: usize,
    stride: usize,
    sum: &mut [i32],
    sqsum: &mut [u32],
    istride: usize,
) {
    sum[..=w].fill(0);
    sqsum[..=w].fill(0);
    for y in 0..h {
        let row = &src[y * stride..y * stride + w];
        let (above, below) = sum.split_at_mut((y + 1) * istride);
        let prev = &above[y * istride..y * istride + w + 1];
        let cur = &mut below[..w + 1];
        let (qabove, qbelow) = sqsum.split_at_mut((y + 1) * istride);
        let qprev = &qabove[y * istride..y * istride + w + 1];
        let qcur = &mut qbelow[..w + 1];
        cur[0] = 0;
        qcur[0] = 0;
        let mut s: i32 = 0;
        let mut q: u32 = 0;
        for x in 0..w {
            let p = i32::from(row[x]);
            s = s.wrapping_add(p);
            q = q.wrapping_add((p * p) as u32);
            cur[x + 1] = prev[x + 1].wrapping_add(s);
            qcur[x + 1] = qprev[x + 1].wrapping_add(q);
        }
    }
}
