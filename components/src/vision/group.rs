//! Grouping of raw detections as OpenCV's `groupRectangles(rects, groupThreshold, eps)` does
//! it, into buffers allocated once.
//!
//! Two rectangles are similar when each of their four edges differs by at most
//! `δ = eps · (min(w₁, w₂) + min(h₁, h₂)) / 2`; the classes are the connected components of that
//! relation (a union-find here). A class's box is the mean of its members (each coordinate
//! `sum · (1/n)` in `f32`, rounded to nearest even), its weight the member count. Classes with
//! `n ≤ groupThreshold` are dropped, and so is a class lying inside another kept class (with a
//! margin of `eps` of the outer box's size) when the outer one has more than `max(3, n)` members
//! or the inner one fewer than 3. Classes come out in the order of their first member.

/// A detected face, in the pixels of the frame given to [`FaceDetector::detect`](super::FaceDetector::detect).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaceBox {
    /// Left edge.
    pub x: i32,
    /// Top edge.
    pub y: i32,
    /// Width.
    pub width: i32,
    /// Height.
    pub height: i32,
    /// How many raw detections were grouped into this box (OpenCV's `numDetections`); 1 when
    /// `min_neighbors` is 0.
    pub neighbors: u32,
}

impl FaceBox {
    /// Intersection over union of two boxes (0 when they do not overlap).
    pub fn iou(&self, other: &FaceBox) -> f64 {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = (self.x + self.width).min(other.x + other.width);
        let y1 = (self.y + self.height).min(other.y + other.height);
        let inter = f64::from((x1 - x0).max(0)) * f64::from((y1 - y0).max(0));
        let union = f64::from(self.width) * f64::from(self.height)
            + f64::from(other.width) * f64::from(other.height)
            - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// Centre of the box.
    pub fn center(&self) -> (f64, f64) {
        (
            f64::from(self.x) + f64::from(self.width) / 2.0,
            f64::from(self.y) + f64::from(self.height) / 2.0,
        )
    }
}

/// A rectangle in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x: i32,
    pub y: i32,
    pub w: i32,
    pub h: i32,
}

fn similar(a: &Rect, b: &Rect, eps: f64) -> bool {
    let delta = eps * f64::from(a.w.min(b.w) + a.h.min(b.h)) * 0.5;
    f64::from((a.x - b.x).abs()) <= delta
        && f64::from((a.y - b.y).abs()) <= delta
        && f64::from((a.x + a.w - b.x - b.w).abs()) <= delta
        && f64::from((a.y + a.h - b.y - b.h).abs()) <= delta
}

/// Round to nearest, ties to even, saturating (OpenCV's `saturate_cast<int>` / `cvRound`).
pub(crate) fn round_f32(v: f32) -> i32 {
    v.round_ties_even() as i32
}

fn round_f64(v: f64) -> i32 {
    v.round_ties_even() as i32
}

/// Preallocated state of the grouping.
#[derive(Debug, Clone)]
pub(crate) struct Grouper {
    parent: Vec<u32>,
    /// Class of each root, in order of first member.
    class_of: Vec<u32>,
    sums: Vec<[i64; 4]>,
    counts: Vec<u32>,
    means: Vec<Rect>,
}

const NONE: u32 = u32::MAX;

impl Grouper {
    /// Room for `capacity` rectangles.
    pub(crate) fn new(capacity: usize) -> Grouper {
        Grouper {
            parent: vec![0; capacity],
            class_of: vec![NONE; capacity],
            sums: vec![[0; 4]; capacity],
            counts: vec![0; capacity],
            means: vec![
                Rect {
                    x: 0,
                    y: 0,
                    w: 0,
                    h: 0
                };
                capacity
            ],
        }
    }

    fn root(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            // Path halving.
            let p = self.parent[i as usize];
            self.parent[i as usize] = self.parent[p as usize];
            i = p;
        }
        i
    }

    /// Groups `rects` (at most the capacity) into `out` (cleared first; its capacity must be
    /// at least `rects.len()`). `threshold == 0` passes the rectangles through with weight 1.
    pub(crate) fn group(
        &mut self,
        rects: &[Rect],
        threshold: u32,
        eps: f64,
        out: &mut Vec<FaceBox>,
    ) {
        out.clear();
        let n = rects.len().min(self.parent.len());
        let rects = &rects[..n];
        if threshold == 0 {
            out.extend(rects.iter().map(|r| FaceBox {
                x: r.x,
                y: r.y,
                width: r.w,
                height: r.h,
                neighbors: 1,
            }));
            return;
        }
        for i in 0..n {
            self.parent[i] = i as u32;
            self.class_of[i] = NONE;
        }
        for i in 0..n {
            for j in i + 1..n {
                if similar(&rects[i], &rects[j], eps) {
                    let (a, b) = (self.root(i as u32), self.root(j as u32));
                    if a != b {
                        // The smaller index becomes the root: deterministic, any choice gives
                        // the same components.
                        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                        self.parent[hi as usize] = lo;
                    }
                }
            }
        }
        let mut nclasses = 0usize;
        for (i, rect) in rects.iter().enumerate() {
            let r = self.root(i as u32) as usize;
            if self.class_of[r] == NONE {
                self.class_of[r] = nclasses as u32;
                self.sums[nclasses] = [0; 4];
                self.counts[nclasses] = 0;
                nclasses += 1;
            }
            let c = self.class_of[r] as usize;
            let s = &mut self.sums[c];
            s[0] += i64::from(rect.x);
            s[1] += i64::from(rect.y);
            s[2] += i64::from(rect.w);
            s[3] += i64::from(rect.h);
            self.counts[c] += 1;
        }
        for c in 0..nclasses {
            let s = 1.0f32 / self.counts[c] as f32;
            let [x, y, w, h] = self.sums[c];
            self.means[c] = Rect {
                x: round_f32(x as f32 * s),
                y: round_f32(y as f32 * s),
                w: round_f32(w as f32 * s),
                h: round_f32(h as f32 * s),
            };
        }
        for i in 0..nclasses {
            let r1 = self.means[i];
            let n1 = self.counts[i];
            if n1 <= threshold {
                continue;
            }
            let inside_other = (0..nclasses).any(|j| {
                let n2 = self.counts[j];
                if j == i || n2 <= threshold {
                    return false;
                }
                let r2 = self.means[j];
                let dx = round_f64(f64::from(r2.w) * eps);
                let dy = round_f64(f64::from(r2.h) * eps);
                r1.x >= r2.x - dx
                    && r1.y >= r2.y - dy
                    && r1.x + r1.w <= r2.x + r2.w + dx
                    && r1.y + r1.h <= r2.y + r2.h + dy
                    && (n2 > n1.max(3) || n1 < 3)
            });
            if !inside_other {
                out.push(FaceBox {
                    x: r1.x,
                    y: r1.y,
                    width: r1.w,
                    height: r1.h,
                    neighbors: n1,
                });
            }
        }
    }
}
