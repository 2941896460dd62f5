//! Unit tests on synthetic inputs (the photographs and OpenCV's cascades are in the
//! integration tests).

use super::cascade::Cascade;
use super::group::{Grouper, Rect};
use super::image::{integral, rgb_to_gray};
use super::*;

/// An 8x8 cascade with one stage of one stump: the bottom half of the window brighter than the
/// top half by a margin (the feature is `bottom - top` over the full width).
const EDGE_CASCADE: &str = r#"<?xml version="1.0"?>
<opencv_storage>
<cascade type_id="opencv-cascade-classifier"><stageType>BOOST</stageType>
  <featureType>HAAR</featureType>
  <height>8</height>
  <width>8</width>
  <featureParams><maxCatCount>0</maxCatCount></featureParams>
  <stages>
    <_>
      <stageThreshold>0.0</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>0 -1 0 0.5</internalNodes>
          <leafValues>-1. 1.</leafValues></_></weakClassifiers></_></stages>
  <features>
    <_>
      <rects>
        <_>0 0 8 4 -1.</_>
        <_>0 4 8 4 1.</_></rects></_></features></cascade>
</opencv_storage>
"#;

fn edge_cascade() -> Cascade {
    Cascade::parse(EDGE_CASCADE, "edge.xml").unwrap()
}

#[test]
fn gray_uses_opencv_weights_and_rounding() {
    // One pixel each: white, black, pure red, green, blue, and a value OpenCV's 15-bit
    // weights round differently from 14-bit ones (96, 64, 2 -> 67).
    let rgb = [
        255, 255, 255, 0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255, 96, 64, 2,
    ];
    let mut gray = [0u8; 6];
    rgb_to_gray(&rgb, 6, 1, 18, &mut gray, 6).unwrap();
    // (9798 R + 19235 G + 3735 B + 16384) >> 15
    assert_eq!(gray, [255, 0, 76, 150, 29, 67]);
    // Strides: a 2x2 image in 3-pixel rows.
    let rgb = [
        10, 10, 10, 20, 20, 20, 9, 9, 9, //
        30, 30, 30, 40, 40, 40, 9, 9, 9,
    ];
    let mut gray = [0u8; 6];
    rgb_to_gray(&rgb, 2, 2, 9, &mut gray, 3).unwrap();
    assert_eq!(gray, [10, 20, 0, 30, 40, 0]);
    assert_eq!(
        rgb_to_gray(&rgb, 2, 2, 5, &mut gray, 3),
        Err(FrameLayoutError::StrideTooSmall { stride: 5, row: 6 })
    );
    assert!(matches!(
        rgb_to_gray(&rgb[..10], 2, 2, 9, &mut gray, 3),
        Err(FrameLayoutError::BufferTooSmall { needed: 15, .. })
    ));
}

#[test]
fn resize_matches_hand_computed_values() {
    let mut r = LinearResizer::new(8, 8);
    // Same size: a copy (across strides).
    let src: Vec<u8> = (0..12).collect();
    let mut dst = [0u8; 16];
    r.resize(&src, 3, 3, 4, &mut dst, 3, 3, 5).unwrap();
    assert_eq!(&dst[..3], &src[..3]);
    assert_eq!(&dst[5..8], &src[4..7]);
    assert_eq!(&dst[10..13], &src[8..11]);
    // Halving: every output is the rounded mean of a 2x2 block ((a+b+c+d+2) >> 2).
    let src = [0u8, 3, 10, 20, 1, 4, 30, 41];
    let mut dst = [0u8; 2];
    r.resize(&src, 4, 2, 4, &mut dst, 2, 1, 2).unwrap();
    assert_eq!(dst, [2, 25]);
    // A constant image stays constant at any size.
    let src = [77u8; 5 * 3];
    let mut dst = [0u8; 8 * 7];
    r.resize(&src, 5, 3, 5, &mut dst, 8, 7, 8).unwrap();
    assert!(dst.iter().all(|&v| v == 77));
    // Doubling a 2x1 ramp: outside samples replicate, inner ones weigh 3/4 and 1/4.
    let src = [0u8, 100];
    let mut dst = [0u8; 4];
    r.resize(&src, 2, 1, 2, &mut dst, 4, 1, 4).unwrap();
    assert_eq!(dst, [0, 25, 75, 100]);
    // Errors instead of panics.
    assert!(matches!(
        r.resize(&src, 2, 1, 2, &mut dst, 9, 1, 9),
        Err(ResizeError::TooLarge { width: 9, .. })
    ));
    assert_eq!(
        r.resize(&src, 0, 1, 2, &mut dst, 4, 1, 4),
        Err(ResizeError::Empty)
    );
    assert!(matches!(
        r.resize(&src, 2, 2, 2, &mut dst, 4, 1, 4),
        Err(ResizeError::Layout(FrameLayoutError::BufferTooSmall { .. }))
    ));
}

#[test]
fn integral_images_match_direct_sums() {
    let (w, h, stride, istride) = (7usize, 5usize, 9usize, 10usize);
    let src: Vec<u8> = (0..stride * h).map(|i| (i * 37 % 256) as u8).collect();
    let mut sum = vec![-1i32; istride * (h + 1)];
    let mut sq = vec![7u32; istride * (h + 1)];
    integral(&src, w, h, stride, &mut sum, &mut sq, istride);
    for y in 0..=h {
        for x in 0..=w {
            let mut s = 0i64;
            let mut q = 0u64;
            for yy in 0..y {
                for xx in 0..x {
                    let p = u64::from(src[yy * stride + xx]);
                    s += p as i64;
                    q += p * p;
                }
            }
            assert_eq!(i64::from(sum[y * istride + x]), s, "sum at ({x}, {y})");
            assert_eq!(u64::from(sq[y * istride + x]), q, "sqsum at ({x}, {y})");
        }
    }
}

fn rect(x: i32, y: i32, s: i32) -> Rect {
    Rect { x, y, w: s, h: s }
}

#[test]
fn grouping_follows_group_rectangles() {
    let mut g = Grouper::new(16);
    let mut out = Vec::with_capacity(16);
    // Four similar boxes, one far away, two similar small ones.
    let rects = [
        rect(100, 100, 50),
        rect(102, 101, 52),
        rect(98, 99, 48),
        rect(101, 103, 50),
        rect(300, 300, 40),
        rect(10, 10, 20),
        rect(11, 10, 20),
    ];
    // minNeighbors 0: the rectangles unchanged.
    g.group(&rects, 0, 0.2, &mut out);
    assert_eq!(out.len(), rects.len());
    assert!(out.iter().all(|b| b.neighbors == 1));
    // minNeighbors 1: groups of 2 or more; the mean rounded to nearest.
    g.group(&rects, 1, 0.2, &mut out);
    let got: Vec<(i32, i32, i32, i32, u32)> = out
        .iter()
        .map(|b| (b.x, b.y, b.width, b.height, b.neighbors))
        .collect();
    // (100+102+98+101)/4 = 100.25, (100+101+99+103)/4 = 100.75, (50+52+48+50)/4 = 50;
    // (10+11)/2 = 10.5 rounds to even (10).
    assert_eq!(got, vec![(100, 101, 50, 50, 4), (10, 10, 20, 20, 2)]);
    // minNeighbors 3: only the group of 4.
    g.group(&rects, 3, 0.2, &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].neighbors, 4);
    // A group inside a larger, stronger one is dropped.
    let nested = [
        rect(0, 0, 100),
        rect(1, 1, 100),
        rect(0, 1, 100),
        rect(1, 0, 100),
        rect(2, 2, 100),
        rect(30, 30, 40),
        rect(31, 30, 40),
    ];
    g.group(&nested, 1, 0.2, &mut out);
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!(out[0].neighbors, 5);
}

/// A 40x24 frame: dark (20) above row 12, bright (200) below, plus noise so that every window
/// has contrast.
fn edge_frame() -> Vec<u8> {
    let (w, h) = (40usize, 24usize);
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let base = if y < 12 { 20 } else { 200 };
            base + ((x * 7 + y * 13) % 5) as u8
        })
        .collect()
}

#[test]
fn detector_scans_windows_as_opencv() {
    let cascade = edge_cascade();
    assert_eq!(cascade.window_size(), (8, 8));
    assert!(cascade.is_stump_based());
    let frame = edge_frame();
    let mut det = FaceDetector::new(
        &cascade,
        40,
        24,
        DetectParams {
            min_neighbors: 0,
            max_size: (8, 8),
            ..DetectParams::default()
        },
    )
    .unwrap();
    let raw: Vec<FaceBox> = det.detect(&frame, 40, 24, 40).unwrap().to_vec();
    // Scale 1 only (max_size 8): step 2; windows with the edge at row 4 of the window are
    // accepted (y = 8); y = 6 and 10 put more dark or bright rows in one half, but stay
    // positive: the feature is `bottom - top`, accepted where it exceeds 0.5 after
    // normalisation. Windows entirely on one side have no contrast (sigma < 10): skipped.
    assert!(!raw.is_empty());
    assert!(raw.iter().all(|b| b.width == 8 && b.height == 8));
    assert!(raw.iter().all(|b| (6..=10).contains(&b.y)), "{raw:?}");
    // Every accepted x is even (step 2); rejections at stage 0 skip the next position, but
    // no window of a row that straddles the edge is rejected, so x covers 0, 2, .., 32.
    let xs: Vec<i32> = raw.iter().filter(|b| b.y == 8).map(|b| b.x).collect();
    assert_eq!(xs, (0..=32).step_by(2).collect::<Vec<i32>>());
    let stats = det.stats();
    assert_eq!(stats.levels, 1);
    assert_eq!(stats.candidates as usize, raw.len());
    // Rows y = 0, 2, .., 16 and x = 0, 2, .., 32: 9 x 17 windows.
    assert_eq!(stats.windows, 9 * 17);
    // The same windows one at a time.
    assert_eq!(
        det.classify_window(&frame, 40, 24, 40, 4, 8).unwrap(),
        WindowVerdict::Accepted
    );
    assert_eq!(
        det.classify_window(&frame, 40, 24, 40, 4, 0).unwrap(),
        WindowVerdict::LowContrast
    );
    // Upside down: the edge window is rejected at stage 0.
    let flipped: Vec<u8> = frame
        .chunks_exact(40)
        .rev()
        .flat_map(|r| r.to_vec())
        .collect();
    assert_eq!(
        det.classify_window(&flipped, 40, 24, 40, 4, 8).unwrap(),
        WindowVerdict::Rejected { stage: 0 }
    );
    assert!(det.detect(&flipped, 40, 24, 40).unwrap().is_empty());
    // With stage-0 rejections the scan skips every other position: 9 rows, of which the
    // three rows straddling the edge (y = 6, 8, 10) are evaluated at 9 x positions (0, 4, ..
    // 32) and the others (no contrast, no skip) at 17.
    assert_eq!(det.stats().windows, 3 * 9 + 6 * 17);
    // Grouped at every scale: each box stands for more than 3 raw detections and lies in
    // the frame.
    let mut grouped = FaceDetector::new(&cascade, 40, 24, DetectParams::default()).unwrap();
    let boxes = grouped.detect(&frame, 40, 24, 40).unwrap();
    assert!(!boxes.is_empty());
    for b in boxes {
        assert!(b.neighbors > 3, "{b:?}");
        assert!(b.x >= 0 && b.y >= 0 && b.x + b.width <= 40 && b.y + b.height <= 24);
    }
}

#[test]
fn detector_refuses_bad_frames_and_parameters() {
    let cascade = edge_cascade();
    let bad = |p: DetectParams| FaceDetector::new(&cascade, 40, 24, p).unwrap_err();
    assert_eq!(
        bad(DetectParams {
            scale_factor: 1.0,
            ..DetectParams::default()
        }),
        DetectorConfigError::ScaleFactor(1.0)
    );
    assert!(matches!(
        bad(DetectParams {
            scale_factor: f64::NAN,
            ..DetectParams::default()
        }),
        DetectorConfigError::ScaleFactor(_)
    ));
    assert_eq!(
        bad(DetectParams {
            max_candidates: 0,
            ..DetectParams::default()
        }),
        DetectorConfigError::NoCandidates
    );
    assert!(matches!(
        FaceDetector::new(&cascade, 0, 24, DetectParams::default()),
        Err(DetectorConfigError::FrameSize { .. })
    ));
    let mut det = FaceDetector::new(&cascade, 40, 24, DetectParams::default()).unwrap();
    let frame = edge_frame();
    assert!(matches!(
        det.detect(&frame, 41, 24, 41),
        Err(FaceDetectError::FrameTooLarge { width: 41, .. })
    ));
    assert!(matches!(
        det.detect(&frame[..100], 40, 24, 40),
        Err(FaceDetectError::Layout(
            FrameLayoutError::BufferTooSmall { .. }
        ))
    ));
    assert!(matches!(
        det.detect(&frame, 40, 24, 39),
        Err(FaceDetectError::Layout(
            FrameLayoutError::StrideTooSmall { .. }
        ))
    ));
    assert_eq!(
        det.classify_window(&frame, 40, 24, 40, 33, 0),
        Err(FaceDetectError::WindowOutside { x: 33, y: 0 })
    );
    // A frame smaller than the window: nothing to find, not an error.
    assert!(det.detect(&frame, 7, 7, 40).unwrap().is_empty());
}

#[test]
fn candidates_beyond_the_capacity_are_counted() {
    let cascade = edge_cascade();
    let mut det = FaceDetector::new(
        &cascade,
        40,
        24,
        DetectParams {
            min_neighbors: 0,
            max_size: (8, 8),
            max_candidates: 5,
            ..DetectParams::default()
        },
    )
    .unwrap();
    let frame = edge_frame();
    let n = det.detect(&frame, 40, 24, 40).unwrap().len();
    assert_eq!(n, 5);
    let stats = det.stats();
    assert_eq!(stats.candidates, 5);
    assert!(stats.dropped > 0, "{stats:?}");
}

#[test]
fn xml_errors_have_positions() {
    for (text, line, column, words) in [
        ("", 1, 1, "no XML element"),
        (
            "<opencv_storage>\n  <cascade>\n",
            3,
            1,
            "ends before <cascade>",
        ),
        ("<a>\n</b>", 2, 1, "malformed XML"),
        ("<other/>", 1, 1, "<opencv_storage>"),
        ("<opencv_storage></opencv_storage>", 1, 1, "is empty"),
        (
            "<opencv_storage>\n<haar type_id=\"opencv-haar-classifier\"><size>20 20</size></haar>\n</opencv_storage>",
            2,
            1,
            "old-format",
        ),
    ] {
        let e = Cascade::parse(text, "x.xml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("x.xml:{line}:{column}: ")),
            "{text:?}: {msg}"
        );
        assert!(msg.contains(words), "{text:?}: {msg}");
    }
    // Missing elements name their parent; trees must point forward; leaves must match nodes.
    for (from, to, words) in [
        ("<stageType>BOOST</stageType>", "", "has no <stageType>"),
        ("<stageType>BOOST", "<stageType>GENTLE", "only BOOST"),
        ("0 -1 0 0.5", "1 -1 0 0.5", "neither a later node"),
        ("-1. 1.", "-1.", "<leafValues> has 1 values"),
        ("0 -1 0 0.5", "0 -1 0", "has 3 numbers"),
        ("<maxCatCount>0", "<maxCatCount>256", "categorical"),
        ("<height>8</height>", "<height>2</height>", "window side"),
        ("<_>0 4 8 4 1.</_>", "<_>0 4 8 4</_>", "has 4 numbers"),
        ("<_>0 4 8 4 1.</_>", "<x>0 4 8 4 1.</x>", "holds <x>"),
    ] {
        assert!(EDGE_CASCADE.contains(from), "{from}");
        let text = EDGE_CASCADE.replacen(from, to, 1);
        let e = Cascade::parse(&text, "edge.xml").unwrap_err();
        assert!(e.position().is_some(), "{e}");
        assert!(e.to_string().contains(words), "{from} -> {to}: {e}");
    }
}

#[test]
fn tree_cascades_evaluate_every_node() {
    // One weak tree of two nodes: node 0 tests the edge feature; if it is below its threshold
    // (dark bottom) the vote is leaf 0 (-1), else node 1 tests the same feature against a
    // high threshold: leaf 1 (+1) below it, leaf 2 (-1) above.
    let tree = EDGE_CASCADE.replace(
        "<internalNodes>0 -1 0 0.5</internalNodes>\n          <leafValues>-1. 1.</leafValues>",
        "<internalNodes>0 1 0 0.5 -1 -2 0 1000.</internalNodes>\n          <leafValues>-1. 1. -1.</leafValues>",
    );
    let c = Cascade::parse(&tree, "tree.xml").unwrap();
    assert!(!c.is_stump_based());
    let frame = edge_frame();
    let mut det = FaceDetector::new(&c, 40, 24, DetectParams::default()).unwrap();
    assert_eq!(
        det.classify_window(&frame, 40, 24, 40, 4, 8).unwrap(),
        WindowVerdict::Accepted
    );
    // A threshold below the feature value sends it to leaf 2.
    let low = tree.replace("0 1000.", "0 0.75");
    let c = Cascade::parse(&low, "tree.xml").unwrap();
    let mut det = FaceDetector::new(&c, 40, 24, DetectParams::default()).unwrap();
    assert_eq!(
        det.classify_window(&frame, 40, 24, 40, 4, 8).unwrap(),
        WindowVerdict::Rejected { stage: 0 }
    );
}

#[test]
fn face_box_overlap_and_centre() {
    let a = FaceBox {
        x: 0,
        y: 0,
        width: 10,
        height: 10,
        neighbors: 1,
    };
    let b = FaceBox { x: 5, ..a };
    // Intersection 50, union 150.
    assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
    assert_eq!(a.iou(&a), 1.0);
    assert_eq!(a.iou(&FaceBox { x: 10, ..a }), 0.0);
    assert_eq!(b.center(), (10.0, 5.0));
}
