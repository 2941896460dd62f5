//! The face detector on real photographs (scikit-image's bundled samples) against OpenCV 4.12's
//! own boxes on them (`opencv_reference.txt`, written by `opencv_reference.py`), on the LFW crops
//! scikit-image ships, on OpenCV's own cascade files, and with a counting allocator to prove
//! that detection allocates nothing.

mod data;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use components::vision::{
    Cascade, CascadeError, DetectParams, FaceBox, FaceDetector, LinearResizer, WindowVerdict,
    rgb_to_gray,
};

use data::{Photo, RefBox};

// ------------------------------------------------------------------------------------------
// Counting allocator (per thread, so that tests running in parallel do not disturb each other)
// ------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: delegates to the system allocator; the counter is a const-initialised thread-local
// Cell without destructor, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn thread_allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// OpenCV's box on the astronaut (Eileen Collins), default cascade, minNeighbors 3.
const ASTRONAUT_FACE: FaceBox = FaceBox {
    x: 177,
    y: 66,
    width: 95,
    height: 95,
    neighbors: 40,
};

/// Photographs in which OpenCV finds no face with the default cascade and minNeighbors 3.
const FACE_FREE: &[&str] = &[
    "coffee.png",
    "chelsea.png",
    "rocket.jpg",
    "camera.png",
    "moon.png",
    "page.png",
    "text.png",
    "brick.png",
    "grass.png",
    "hubble_deep_field.jpg",
    "horse.png",
    "logo.png",
    "motorcycle_left.png",
    "motorcycle_right.png",
    "phantom.png",
    "ihc.png",
    "color.png",
    "chessboard_GRAY.png",
    "chessboard_RGB.png",
    "microaneurysms.png",
    "retina.jpg",
];

fn detector_for(
    cascade: &Cascade,
    photos: &[(String, Photo)],
    params: DetectParams,
) -> FaceDetector {
    let w = photos.iter().map(|(_, p)| p.width).max().unwrap_or(1);
    let h = photos.iter().map(|(_, p)| p.height).max().unwrap_or(1);
    FaceDetector::new(cascade, w, h, params).unwrap()
}

fn as_ref(b: &FaceBox) -> RefBox {
    RefBox {
        x: b.x,
        y: b.y,
        w: b.width,
        h: b.height,
        n: b.neighbors,
    }
}

fn with_min_neighbors(d: &FaceDetector, mn: u32) -> DetectParams {
    DetectParams {
        min_neighbors: mn,
        ..*d.params()
    }
}

fn load_all(dir: &Path, names: &[&str]) -> Vec<(String, Photo)> {
    names
        .iter()
        .map(|n| (n.to_string(), data::load(&dir.join(n)).unwrap()))
        .collect()
}

/// Every PNG and JPEG in the data directory.
fn all_photographs(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png") || n.ends_with(".jpg"))
        .collect();
    names.sort();
    names
}

// ------------------------------------------------------------------------------------------
// Photographs
// ------------------------------------------------------------------------------------------

#[test]
fn vision_astronaut_has_one_face_where_opencv_finds_it() {
    let Some((dir, cascade)) = data::photo_prerequisites("vision_astronaut") else {
        return;
    };
    let cascade = Cascade::from_file(&cascade).unwrap();
    let photo = data::load(&dir.join("astronaut.png")).unwrap();
    let mut det =
        FaceDetector::new(&cascade, photo.width, photo.height, DetectParams::default()).unwrap();
    let faces = det
        .detect(&photo.gray, photo.width, photo.height, photo.width)
        .unwrap()
        .to_vec();
    println!(
        "astronaut: {faces:?} (OpenCV 4.12: {ASTRONAUT_FACE:?}); {:?}",
        det.stats()
    );
    assert_eq!(faces.len(), 1, "{faces:?}");
    let iou = faces[0].iou(&ASTRONAUT_FACE);
    assert!(iou >= 0.5, "IoU {iou} with OpenCV's box");
    // The implementation reproduces OpenCV's arithmetic: the box is OpenCV's to the pixel.
    assert_eq!(faces[0], ASTRONAUT_FACE);
}

#[test]
fn vision_no_face_in_photographs_without_one() {
    let Some((dir, cascade)) = data::photo_prerequisites("vision_no_face") else {
        return;
    };
    let cascade = Cascade::from_file(&cascade).unwrap();
    let photos = load_all(&dir, FACE_FREE);
    let mut det = detector_for(&cascade, &photos, DetectParams::default());
    for (name, p) in &photos {
        let faces = det
            .detect(&p.gray, p.width, p.height, p.width)
            .unwrap()
            .to_vec();
        println!(
            "{name} {}x{}: {} raw detections, faces {faces:?}",
            p.width,
            p.height,
            det.stats().candidates
        );
        assert!(faces.is_empty(), "{name}: {faces:?}");
    }
}

/// Compares raw detections and grouped boxes with OpenCV's on `names`; exact for PNG (lossless
/// pixels, identical to OpenCV's input). JPEGs are decoded by a different decoder than
/// OpenCV's reference (zune-jpeg, not libjpeg-turbo) and may differ by a level here and there:
/// for them only the grouped boxes are compared.
fn compare_with_opencv(dir: &Path, cascade_file: &Path, key: &str, names: &[String]) {
    let cascade = Cascade::from_file(cascade_file).unwrap();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let photos = load_all(dir, &names);
    let mut det = detector_for(&cascade, &photos, DetectParams::default());
    let mut compared = 0;
    for (name, p) in &photos {
        let Some(ref_raw) = data::opencv_reference(name, key, "raw") else {
            continue;
        };
        let ref_mn3 = data::opencv_reference(name, key, "mn3").unwrap_or_default();
        compared += 1;
        let raw_params = with_min_neighbors(&det, 0);
        let mut raw_det = FaceDetector::new(&cascade, p.width, p.height, raw_params).unwrap();
        let raw: BTreeSet<RefBox> = raw_det
            .detect(&p.gray, p.width, p.height, p.width)
            .unwrap()
            .iter()
            .map(as_ref)
            .collect();
        let ref_raw: BTreeSet<RefBox> = ref_raw.into_iter().collect();
        let grouped: Vec<RefBox> = det
            .detect(&p.gray, p.width, p.height, p.width)
            .unwrap()
            .iter()
            .map(as_ref)
            .collect();
        let mut grouped_sorted = grouped.clone();
        grouped_sorted.sort();
        let mut ref_sorted = ref_mn3.clone();
        ref_sorted.sort();
        let only_mine = raw.difference(&ref_raw).count();
        let only_cv = ref_raw.difference(&raw).count();
        println!(
            "{key} {name} {}x{}: raw {} (OpenCV {}, {only_mine} only here, {only_cv} only in \
             OpenCV); boxes {grouped:?} (OpenCV {ref_mn3:?})",
            p.width,
            p.height,
            raw.len(),
            ref_raw.len()
        );
        if name.ends_with(".png") {
            assert_eq!(
                raw, ref_raw,
                "{key} {name}: raw detections differ from OpenCV's"
            );
        }
        assert_eq!(
            grouped_sorted, ref_sorted,
            "{key} {name}: boxes differ from OpenCV's"
        );
    }
    assert!(
        compared > 0,
        "no photograph of the reference was found in {}",
        dir.display()
    );
}

#[test]
fn vision_matches_opencv_on_every_packaged_photograph() {
    let Some((dir, cascade)) = data::photo_prerequisites("vision_matches_opencv") else {
        return;
    };
    let names = all_photographs(&dir);
    compare_with_opencv(&dir, &cascade, "default", &names);
}

#[test]
fn vision_tree_cascades_match_opencv() {
    let Some((dir, _)) = data::photo_prerequisites("vision_tree_cascades") else {
        return;
    };
    let names: Vec<String> = ["astronaut.png", "camera.png", "coins.png", "chelsea.png"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for (key, file) in [
        ("alt", "haarcascade_frontalface_alt.xml"),
        ("alt2", "haarcascade_frontalface_alt2.xml"),
    ] {
        let path = match data::haar(file) {
            Ok(p) => p,
            Err(why) => return data::missing("vision_tree_cascades", &why),
        };
        let c = Cascade::from_file(&path).unwrap();
        println!(
            "{file}: {} stages, {} weak classifiers, stumps: {}",
            c.stage_count(),
            c.weak_count(),
            c.is_stump_based()
        );
        compare_with_opencv(&dir, &path, key, &names);
    }
}

// ------------------------------------------------------------------------------------------
// LFW crops (100 faces, then 100 non-faces, 25x25, float in [0, 1])
// ------------------------------------------------------------------------------------------

#[test]
fn vision_lfw_subset_window_rates() {
    let Some((dir, cascade)) = data::photo_prerequisites("vision_lfw_subset") else {
        return;
    };
    let path = dir.join("lfw_subset.npy");
    if !path.exists() {
        return data::missing(
            "vision_lfw_subset",
            &format!("{} is missing", path.display()),
        );
    }
    let (shape, values) = data::load_npy_f64(&path);
    assert_eq!(shape, vec![200, 25, 25]);
    let crops: Vec<Vec<u8>> = values
        .chunks_exact(25 * 25)
        .map(|c| {
            c.iter()
                .map(|v| (v * 255.0).round_ties_even().clamp(0.0, 255.0) as u8)
                .collect()
        })
        .collect();
    let cascade = Cascade::from_file(&cascade).unwrap();
    // One window per crop, at its own scale.
    let mut det = FaceDetector::new(&cascade, 50, 50, DetectParams::default()).unwrap();
    let accepted = |det: &mut FaceDetector, range: std::ops::Range<usize>| {
        range
            .filter(|&i| {
                det.classify_window(&crops[i], 25, 25, 25, 0, 0).unwrap() == WindowVerdict::Accepted
            })
            .count()
    };
    let faces = accepted(&mut det, 0..100);
    let non_faces = accepted(&mut det, 100..200);
    // The crops upscaled 2x (bit-exact bilinear) and searched at every scale, raw detections.
    let mut resizer = LinearResizer::new(50, 50);
    let mut det2 = FaceDetector::new(
        &cascade,
        50,
        50,
        DetectParams {
            min_neighbors: 0,
            ..DetectParams::default()
        },
    )
    .unwrap();
    let mut big = vec![0u8; 50 * 50];
    let mut found = [0usize; 2];
    for (i, crop) in crops.iter().enumerate() {
        resizer
            .resize(crop, 25, 25, 25, &mut big, 50, 50, 50)
            .unwrap();
        if !det2.detect(&big, 50, 50, 50).unwrap().is_empty() {
            found[i / 100] += 1;
        }
    }
    println!(
        "LFW subset, one 24x24 window per 25x25 crop: faces accepted {faces}/100, non-faces \
         {non_faces}/100; upscaled to 50x50, any raw detection: faces {}/100, non-faces {}/100 \
         (OpenCV 4.12 on the same crops: 81/100, 0/100; 92/100, 0/100)",
        found[0], found[1]
    );
    // Measured 81 and 92 here (as OpenCV); the floors leave a margin.
    assert!(faces >= 75, "faces accepted {faces}/100");
    assert!(found[0] >= 85, "faces found when upscaled {}/100", found[0]);
    assert_eq!(non_faces, 0);
    assert_eq!(found[1], 0);
}

// ------------------------------------------------------------------------------------------
// Realtime: no allocation per frame
// ------------------------------------------------------------------------------------------

/// A 640x480 RGB frame with the astronaut photograph in it (cropped to 480 rows, on grey).
fn astronaut_frame(p: &Photo) -> Vec<u8> {
    let rgb = p.rgb.as_ref().expect("astronaut.png is in colour");
    let mut frame = vec![128u8; 640 * 480 * 3];
    let (ox, oy) = (64, 16); // the photograph's (64.., 16..) region is the frame's (64.., 0..)
    for y in 0..480 {
        for x in 0..(p.width.min(640 - ox)) {
            let s = ((y + oy) * p.width + x) * 3;
            let d = (y * 640 + x + ox) * 3;
            frame[d..d + 3].copy_from_slice(&rgb[s..s + 3]);
        }
    }
    frame
}

#[test]
fn vision_detect_allocates_nothing() {
    let Some((dir, cascade)) = data::photo_prerequisites("vision_detect_allocates_nothing") else {
        return;
    };
    let cascade = Cascade::from_file(&cascade).unwrap();
    let photo = data::load(&dir.join("astronaut.png")).unwrap();
    let frame = astronaut_frame(&photo);
    let mut det = FaceDetector::new(&cascade, 640, 480, DetectParams::default()).unwrap();
    let mut gray = vec![0u8; 640 * 480];
    let mut found = Vec::with_capacity(3);
    // The counter counts this thread's allocations.
    let probe = thread_allocs();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert_eq!(thread_allocs(), probe + 1);
    let before = thread_allocs();
    for _ in 0..3 {
        rgb_to_gray(&frame, 640, 480, 640 * 3, &mut gray, 640).unwrap();
        let faces = det.detect(&gray, 640, 480, 640).unwrap();
        found.push(faces.first().copied());
    }
    // A smaller frame through the same buffers, and a rejected one (errors allocate nothing
    // either).
    let _ = det.detect(&gray, 320, 240, 640).unwrap();
    assert!(det.detect(&gray, 641, 480, 641).is_err());
    let allocs = thread_allocs() - before;
    assert_eq!(allocs, 0, "detect allocated {allocs} times over 5 calls");
    // The frame shows the face 64 px right and 16 px up of where it is in the photograph.
    let f = found[0].expect("the astronaut's face");
    assert!(found.iter().all(|b| *b == Some(f)), "{found:?}");
    let expected = FaceBox {
        x: ASTRONAUT_FACE.x + 64,
        y: ASTRONAUT_FACE.y - 16,
        ..ASTRONAUT_FACE
    };
    assert!(f.iou(&expected) >= 0.5, "{f:?} vs {expected:?}");
}

// ------------------------------------------------------------------------------------------
// Cascade files: OpenCV's own, and malformed ones
// ------------------------------------------------------------------------------------------

#[test]
fn vision_loads_or_refuses_every_opencv_cascade() {
    let dir = Path::new(data::HAAR_DIR);
    if !dir.exists() {
        return data::missing(
            "vision_cascades",
            &format!("{} is missing (apt-get install opencv-data)", dir.display()),
        );
    }
    let load = |name: &str| Cascade::from_file(dir.join(name));
    for ok in [
        "haarcascade_frontalface_default.xml",
        "haarcascade_frontalface_alt.xml",
        "haarcascade_frontalface_alt2.xml",
        "haarcascade_frontalface_alt_tree.xml",
        "haarcascade_profileface.xml",
        "haarcascade_eye.xml",
        "haarcascade_frontalcatface.xml",
    ] {
        let c = load(ok).unwrap_or_else(|e| panic!("{e}"));
        assert!(c.stage_count() > 0 && c.feature_count() > 0);
    }
    let default = load("haarcascade_frontalface_default.xml").unwrap();
    assert_eq!(default.window_size(), (24, 24));
    assert_eq!(default.stage_count(), 25);
    assert_eq!(default.weak_count(), 2913);
    assert!(default.is_stump_based());
    assert!(
        !load("haarcascade_frontalface_alt2.xml")
            .unwrap()
            .is_stump_based()
    );

    // Tilted features: refused at the first one (line 6140, `<tilted>1`).
    let e = load("haarcascade_eye_tree_eyeglasses.xml").unwrap_err();
    println!("{e}");
    assert!(matches!(e, CascadeError::Unsupported { .. }), "{e}");
    assert_eq!(e.position().map(|p| p.0), Some(6140), "{e}");
    assert!(e.to_string().contains("tilted"), "{e}");
    // The old format.
    let e = load("haarcascade_licence_plate_rus_16stages.xml").unwrap_err();
    println!("{e}");
    assert!(e.to_string().contains("old-format"), "{e}");
    // Every Haar file loads or is refused with a position, none panics.
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        match Cascade::from_file(&path) {
            Ok(c) => println!("{}: {} stages", path.display(), c.stage_count()),
            Err(e) => {
                assert!(e.position().is_some(), "{e}");
                println!("{e}");
            }
        }
    }
    // LBP cascades.
    let lbp = Path::new(data::LBP_DIR).join("lbpcascade_frontalface.xml");
    if lbp.exists() {
        let e = Cascade::from_file(&lbp).unwrap_err();
        println!("{e}");
        assert!(matches!(e, CascadeError::Unsupported { .. }), "{e}");
        assert!(e.to_string().contains("LBP"), "{e}");
    }
}

/// A file in the temporary directory, removed on drop.
struct TempFile(PathBuf);

impl TempFile {
    fn new(name: &str, content: &str) -> TempFile {
        let p = std::env::temp_dir().join(format!("opros-vision-{}-{name}", std::process::id()));
        std::fs::write(&p, content).unwrap();
        TempFile(p)
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

const SMALL_CASCADE: &str = r#"<?xml version="1.0"?>
<opencv_storage>
<cascade type_id="opencv-cascade-classifier"><stageType>BOOST</stageType>
  <featureType>HAAR</featureType>
  <height>4</height>
  <width>4</width>
  <stageParams><maxWeakCount>1</maxWeakCount></stageParams>
  <featureParams><maxCatCount>0</maxCatCount></featureParams>
  <stageNum>1</stageNum>
  <stages>
    <_>
      <maxWeakCount>1</maxWeakCount>
      <stageThreshold>-1.0</stageThreshold>
      <weakClassifiers>
        <_>
          <internalNodes>0 -1 0 0.5</internalNodes>
          <leafValues>-1. 1.</leafValues></_></weakClassifiers></_></stages>
  <features>
    <_>
      <rects>
        <_>0 0 4 2 -1.</_>
        <_>0 2 4 2 1.</_></rects></_></features></cascade>
</opencv_storage>
"#;

#[test]
fn vision_cascade_errors_name_file_line_and_column() {
    assert!(Cascade::parse(SMALL_CASCADE, "small.xml").is_ok());
    // (broken text, expected line, column, words in the message)
    let cases: &[(&str, &str, usize, usize, &str)] = &[
        (
            "bad threshold",
            "<stageThreshold>-1.0</stageThreshold>",
            13,
            23,
            "'x1.0' is not a number",
        ),
        ("bad node", "0 -1 0 0.5", 16, 26, "'zero' is not an integer"),
        ("feature index", "0 -1 0 0.5", 16, 31, "feature index 7"),
        (
            "rect outside",
            "<_>0 2 4 2 1.</_>",
            22,
            12,
            "not inside the 4x4 window",
        ),
        (
            "unclosed element",
            "</features></cascade>",
            23,
            1,
            "malformed XML",
        ),
    ];
    let replacements = [
        "<stageThreshold>x1.0</stageThreshold>",
        "zero -1 0 0.5",
        "0 -1 7 0.5",
        "<_>0 2 4 3 1.</_>",
        "</features>",
    ];
    for ((what, from, line, column, words), to) in cases.iter().zip(replacements) {
        assert!(SMALL_CASCADE.contains(from), "{what}");
        let text = SMALL_CASCADE.replacen(from, to, 1);
        let file = TempFile::new("bad.xml", &text);
        let e = Cascade::from_file(&file.0).unwrap_err();
        let msg = e.to_string();
        println!("{what}: {msg}");
        let want = format!("{}:{line}:{column}: ", file.0.display());
        assert!(
            msg.starts_with(&want),
            "{what}: '{msg}' should start with '{want}'"
        );
        assert!(msg.contains(words), "{what}: '{msg}'");
    }
    // An LBP cascade, written small.
    let lbp = SMALL_CASCADE.replace("<featureType>HAAR", "<featureType>LBP");
    let e = Cascade::parse(&lbp, "lbp.xml").unwrap_err();
    assert_eq!(e.position(), Some((4, 16)), "{e}");
    assert!(matches!(e, CascadeError::Unsupported { .. }), "{e}");
    // A tilted feature.
    let tilted = SMALL_CASCADE.replace("</rects></_>", "</rects>\n      <tilted>1</tilted></_>");
    let e = Cascade::parse(&tilted, "tilted.xml").unwrap_err();
    assert_eq!(e.position(), Some((23, 15)), "{e}");
    // A missing file.
    let e = Cascade::from_file("/nonexistent/cascade.xml").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/cascade.xml: cannot read"),
        "{e}"
    );
}
