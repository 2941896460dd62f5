//! Where the vision tests get their inputs: the photographs scikit-image ships (found through
//! the test suite's Python virtualenv), the Haar cascades Debian's `opencv-data` ships, and
//! decoding of PNG (`png` crate), JPEG (`zune-jpeg`) and `.npy` (read here: a header and raw
//! little-endian values).
//!
//! A missing prerequisite fails the test when `CI=true`, and otherwise prints why the test did
//! not run.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Debian's `opencv-data` (`apt-get install opencv-data`).
pub const HAAR_DIR: &str = "/usr/share/opencv4/haarcascades";
pub const LBP_DIR: &str = "/usr/share/opencv4/lbpcascades";

/// `CI=true`: a missing prerequisite is a failure, not a skip.
fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// Reports a missing prerequisite: panics in CI, prints a SKIPPED line otherwise.
pub fn missing(test: &str, why: &str) {
    if in_ci() {
        panic!("{test}: prerequisite missing (CI=true): {why}");
    }
    println!("SKIPPED: {test}: {why}");
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_owned)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The Python of the test suite: `$OPROS_PY`, else `<repo>/.venv/bin/python`.
fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("OPROS_PY") {
        return Some(PathBuf::from(p));
    }
    let venv = repo_root().join(".venv/bin/python");
    venv.exists().then_some(venv)
}

/// scikit-image's bundled data directory, or why it cannot be found.
pub fn skimage_data() -> Result<PathBuf, String> {
    let Some(py) = python() else {
        return Err(format!(
            "no Python found: set OPROS_PY or create {}/.venv (scripts/test.sh does, with \
             scripts/requirements.txt)",
            repo_root().display()
        ));
    };
    let out = Command::new(&py)
        .args([
            "-c",
            "import skimage, os; print(os.path.dirname(skimage.__file__))",
        ])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", py.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{} has no scikit-image (pip install -r scripts/requirements.txt): {}",
            py.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()).join("data");
    if !dir.join("astronaut.png").exists() {
        return Err(format!("{} holds no astronaut.png", dir.display()));
    }
    Ok(dir)
}

/// A cascade file of `opencv-data`, or why it is missing.
pub fn haar(name: &str) -> Result<PathBuf, String> {
    let p = Path::new(HAAR_DIR).join(name);
    if p.exists() {
        Ok(p)
    } else {
        Err(format!(
            "{} is missing (apt-get install opencv-data; scripts/test.sh installs it)",
            p.display()
        ))
    }
}

/// Both prerequisites of the photograph tests, or `None` after reporting what is missing.
pub fn photo_prerequisites(test: &str) -> Option<(PathBuf, PathBuf)> {
    let cascade = match haar("haarcascade_frontalface_default.xml") {
        Ok(p) => p,
        Err(why) => {
            missing(test, &why);
            return None;
        }
    };
    match skimage_data() {
        Ok(d) => Some((d, cascade)),
        Err(why) => {
            missing(test, &why);
            None
        }
    }
}

/// A decoded photograph: 8-bit grey, tightly packed, and the RGB it came from if it had colour.
pub struct Photo {
    pub width: usize,
    pub height: usize,
    pub gray: Vec<u8>,
    pub rgb: Option<Vec<u8>>,
}

fn from_channels(width: usize, height: usize, channels: usize, px: &[u8]) -> Photo {
    match channels {
        1 | 2 => Photo {
            width,
            height,
            gray: px.chunks_exact(channels).map(|c| c[0]).collect(),
            rgb: None,
        },
        _ => {
            // Colour (alpha dropped), converted with the detector's own RGB→grey.
            let rgb: Vec<u8> = px
                .chunks_exact(channels)
                .flat_map(|c| [c[0], c[1], c[2]])
                .collect();
            let mut gray = vec![0; width * height];
            components::vision::rgb_to_gray(&rgb, width, height, width * 3, &mut gray, width)
                .expect("a packed buffer");
            Photo {
                width,
                height,
                gray,
                rgb: Some(rgb),
            }
        }
    }
}

/// Decodes a PNG or JPEG photograph.
pub fn load(path: &Path) -> Result<Photo, String> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let at = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    match ext {
        "png" => load_png(path).map_err(|e| at(&e)),
        "jpg" | "jpeg" => load_jpeg(path).map_err(|e| at(&e)),
        _ => Err(at(&"not a .png or .jpg file")),
    }
}

fn load_png(path: &Path) -> Result<Photo, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| e.to_string())?;
    let size = reader.output_buffer_size().ok_or("image too large")?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!("{:?} samples after expansion", info.bit_depth));
    }
    let px: Vec<u8> = (0..h)
        .flat_map(|y| buf[y * info.line_size..y * info.line_size + w * channels].to_vec())
        .collect();
    Ok(from_channels(w, h, channels, &px))
}

fn load_jpeg(path: &Path) -> Result<Photo, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let opts = zune_jpeg::zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_jpeg::zune_core::colorspace::ColorSpace::RGB);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(
        zune_jpeg::zune_core::bytestream::ZCursor::new(&bytes),
        opts,
    );
    let px = dec.decode().map_err(|e| format!("{e:?}"))?;
    let (w, h) = dec.dimensions().ok_or("no dimensions")?;
    if px.len() != w * h * 3 {
        return Err(format!("{} bytes decoded for {w}x{h} RGB", px.len()));
    }
    Ok(from_channels(w, h, 3, &px))
}

/// A `.npy` array of little-endian `f64`: its shape and values.
pub fn load_npy_f64(path: &Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..6],
        b"\x93NUMPY",
        "{}: not a .npy file",
        path.display()
    );
    let (major, header_start) = (bytes[6], 8);
    let (hlen, header_start) = if major == 1 {
        (
            u16::from_le_bytes([bytes[8], bytes[9]]) as usize,
            header_start + 2,
        )
    } else {
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            header_start + 4,
        )
    };
    let header = std::str::from_utf8(&bytes[header_start..header_start + hlen])
        .unwrap_or_else(|e| panic!("{}: header: {e}", path.display()));
    assert!(
        header.contains("'descr': '<f8'"),
        "{}: expected little-endian f64, header {header}",
        path.display()
    );
    assert!(
        header.contains("'fortran_order': False"),
        "{}: expected C order",
        path.display()
    );
    let shape_txt = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .unwrap_or_else(|| panic!("{}: no shape in {header}", path.display()));
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap_or_else(|e| panic!("shape '{s}': {e}")))
        .collect();
    let data = &bytes[header_start + hlen..];
    let n: usize = shape.iter().product();
    assert_eq!(data.len(), n * 8, "{}: data size", path.display());
    let values = data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    (shape, values)
}

/// One line of the OpenCV reference: a box found by OpenCV 4.12 on a photograph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct RefBox {
    pub x: i32,
    pub y: i32,
    pub w: i32,
    pub h: i32,
    /// numDetections for grouped boxes, 1 for raw ones.
    pub n: u32,
}

/// The boxes OpenCV found (`opencv_reference.txt`) for `image`, `cascade` and `kind` (`raw`
/// for minNeighbors 0, `mn3` for minNeighbors 3), and whether the image is listed at all.
pub fn opencv_reference(image: &str, cascade: &str, kind: &str) -> Option<Vec<RefBox>> {
    let text = include_str!("opencv_reference.txt");
    let mut listed = false;
    let mut out = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f[0] != image || f[1] != cascade {
            continue;
        }
        listed = true;
        if f[2] != kind || f.len() < 4 {
            continue;
        }
        let v: Vec<i64> = f[3..]
            .iter()
            .map(|s| s.parse().unwrap_or_else(|e| panic!("'{line}': {e}")))
            .collect();
        out.push(RefBox {
            x: v[0] as i32,
            y: v[1] as i32,
            w: v[2] as i32,
            h: v[3] as i32,
            n: v.get(4).copied().unwrap_or(1) as u32,
        });
    }
    listed.then_some(out)
}
