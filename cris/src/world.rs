//! A simple 2-D world of obstacles: axis-aligned rectangles and circles. The simulated base
//! ([`crate::sim`]) moves in it; a simulated sensor can look into the same world.
//!
//! The profile carries a world as a string: items separated by `;`, each `rect:x0,y0,x1,y1`
//! (two opposite corners, metres, any order) or `circle:x,y,r`. Whitespace around items and
//! numbers is allowed; empty items are ignored, so an empty string is an empty world.
//!
//! ```
//! let w = cris::world::World::parse("rect:2,-1,2.1,1; circle:0,3,0.5").unwrap();
//! assert_eq!(w.shapes().len(), 2);
//! ```

use std::fmt;
use std::str::FromStr;

/// An obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// An axis-aligned filled rectangle, `x0 < x1`, `y0 < y1` \[m\].
    Rect {
        /// Smaller x.
        x0: f64,
        /// Smaller y.
        y0: f64,
        /// Larger x.
        x1: f64,
        /// Larger y.
        y1: f64,
    },
    /// A filled circle \[m\].
    Circle {
        /// Centre x.
        x: f64,
        /// Centre y.
        y: f64,
        /// Radius, positive.
        r: f64,
    },
}

impl Shape {
    /// The point of the shape nearest to (`px`, `py`) and its distance (zero inside the shape).
    pub fn closest_point(&self, px: f64, py: f64) -> (f64, f64, f64) {
        match *self {
            Shape::Rect { x0, y0, x1, y1 } => {
                let cx = px.clamp(x0, x1);
                let cy = py.clamp(y0, y1);
                (cx, cy, (px - cx).hypot(py - cy))
            }
            Shape::Circle { x, y, r } => {
                let d = (px - x).hypot(py - y);
                if d <= r {
                    (px, py, 0.0)
                } else {
                    let k = r / d;
                    (x + (px - x) * k, y + (py - y) * k, d - r)
                }
            }
        }
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Shape::Rect { x0, y0, x1, y1 } => write!(f, "rect:{x0},{y0},{x1},{y1}"),
            Shape::Circle { x, y, r } => write!(f, "circle:{x},{y},{r}"),
        }
    }
}

/// The nearest obstacle point to a disc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Distance from the disc's rim to the obstacle (negative when overlapping) \[m\].
    pub clearance: f64,
    /// The obstacle point nearest to the disc's centre.
    pub x: f64,
    /// The obstacle point nearest to the disc's centre.
    pub y: f64,
}

/// A set of obstacles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct World {
    shapes: Vec<Shape>,
}

/// A world string that could not be parsed, with the 1-based column of the offending part.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("world `{input}`, column {column}: {message}")]
pub struct WorldParseError {
    /// The whole world string.
    pub input: String,
    /// 1-based column (in characters) of the offending item or number.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl World {
    /// A world with no obstacles.
    pub fn empty() -> Self {
        World::default()
    }

    /// A world with the given obstacles.
    pub fn new(shapes: Vec<Shape>) -> Self {
        World { shapes }
    }

    /// The obstacles.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Parses a world string (see the module documentation).
    pub fn parse(input: &str) -> Result<World, WorldParseError> {
        let err = |byte: usize, message: String| WorldParseError {
            input: input.to_owned(),
            column: input.char_indices().take_while(|(i, _)| *i < byte).count() + 1,
            message,
        };
        let mut shapes = Vec::new();
        let mut item_start = 0usize;
        for raw in input.split(';') {
            let this_start = item_start;
            item_start += raw.len() + 1;
            let lead = raw.len() - raw.trim_start().len();
            let item = raw.trim();
            if item.is_empty() {
                continue;
            }
            let at = this_start + lead;
            let Some((kind, args)) = item.split_once(':') else {
                return Err(err(
                    at,
                    format!(
                        "`{item}` is not an obstacle (expected `rect:x0,y0,x1,y1` or `circle:x,y,r`)"
                    ),
                ));
            };
            let kind = kind.trim();
            let args_at = at + item.find(':').unwrap_or(0) + 1;
            let mut nums = [0.0f64; 4];
            let mut count = 0usize;
            let mut field_at = args_at;
            for field in args.split(',') {
                let f_lead = field.len() - field.trim_start().len();
                let text = field.trim();
                if count < 4 {
                    let v: f64 = text.parse().map_err(|_| {
                        err(
                            field_at + f_lead,
                            format!("`{text}` is not a number (metres, e.g. `1.5`)"),
                        )
                    })?;
                    if !v.is_finite() {
                        return Err(err(field_at + f_lead, format!("`{text}` is not finite")));
                    }
                    nums[count] = v;
                }
                count += 1;
                field_at += field.len() + 1;
            }
            let shape = match kind {
                "rect" => {
                    if count != 4 {
                        return Err(err(
                            at,
                            format!("a rect needs 4 numbers `x0,y0,x1,y1`, found {count}"),
                        ));
                    }
                    let [a, b, c, d] = nums;
                    let (x0, x1) = (a.min(c), a.max(c));
                    let (y0, y1) = (b.min(d), b.max(d));
                    if x1 - x0 <= 0.0 || y1 - y0 <= 0.0 {
                        return Err(err(at, format!("rect `{item}` has zero width or height")));
                    }
                    Shape::Rect { x0, y0, x1, y1 }
                }
                "circle" => {
                    if count != 3 {
                        return Err(err(
                            at,
                            format!("a circle needs 3 numbers `x,y,r`, found {count}"),
                        ));
                    }
                    if nums[2] <= 0.0 {
                        return Err(err(at, format!("circle `{item}` needs a positive radius")));
                    }
                    Shape::Circle {
                        x: nums[0],
                        y: nums[1],
                        r: nums[2],
                    }
                }
                other => {
                    return Err(err(
                        at,
                        format!("unknown obstacle kind `{other}` (expected `rect` or `circle`)"),
                    ));
                }
            };
            shapes.push(shape);
        }
        Ok(World { shapes })
    }

    /// The obstacle point nearest to a disc of `radius` centred at (`x`, `y`), if any obstacle.
    pub fn nearest(&self, x: f64, y: f64, radius: f64) -> Option<Contact> {
        let mut best: Option<Contact> = None;
        for s in &self.shapes {
            let (cx, cy, d) = s.closest_point(x, y);
            let clearance = d - radius;
            if best.is_none_or(|b| clearance < b.clearance) {
                best = Some(Contact {
                    clearance,
                    x: cx,
                    y: cy,
                });
            }
        }
        best
    }

    /// Whether a disc of `radius` centred at (`x`, `y`) overlaps any obstacle.
    pub fn collides(&self, x: f64, y: f64, radius: f64) -> bool {
        self.shapes.iter().any(|s| s.closest_point(x, y).2 < radius)
    }
}

impl FromStr for World {
    type Err = WorldParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        World::parse(s)
    }
}

impl fmt::Display for World {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.shapes.iter().enumerate() {
            if i > 0 {
                f.write_str(";")?;
            }
            write!(f, "{s}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_round_trips() {
        let w = World::parse(" rect:2,1,1,-1 ; circle: 0 , 3 , 0.5 ;").unwrap();
        assert_eq!(
            w.shapes(),
            &[
                Shape::Rect {
                    x0: 1.0,
                    y0: -1.0,
                    x1: 2.0,
                    y1: 1.0
                },
                Shape::Circle {
                    x: 0.0,
                    y: 3.0,
                    r: 0.5
                }
            ]
        );
        assert_eq!(World::parse(&w.to_string()).unwrap(), w);
        assert_eq!(World::parse("").unwrap(), World::empty());
        assert_eq!(World::parse(" ; ;").unwrap(), World::empty());
    }

    #[test]
    fn errors_name_the_column_and_the_problem() {
        let e = World::parse("rect:0,0,1,1;circle:1,2").unwrap_err();
        assert_eq!(e.column, 14, "{e}");
        assert!(e.message.contains("a circle needs 3 numbers"), "{e}");
        let e = World::parse("rect:0,0,x,1").unwrap_err();
        assert_eq!(e.column, 10, "{e}");
        assert!(e.message.contains("`x` is not a number"), "{e}");
        let e = World::parse("rect:0,0,1,1;  box:1,1,2,2").unwrap_err();
        assert_eq!(e.column, 16);
        assert!(e.message.contains("unknown obstacle kind `box`"), "{e}");
        let e = World::parse("circle:0,0,-1").unwrap_err();
        assert!(e.message.contains("positive radius"), "{e}");
        let e = World::parse("rect:0,0,0,1").unwrap_err();
        assert!(e.message.contains("zero width"), "{e}");
        let e = World::parse("rect 0 0 1 1").unwrap_err();
        assert!(e.message.contains("is not an obstacle"), "{e}");
        let e = World::parse("circle:0,0,inf").unwrap_err();
        assert!(e.message.contains("not finite"), "{e}");
        let e = World::parse("rect:0,0,1,1,5").unwrap_err();
        assert!(e.message.contains("found 5"), "{e}");
        assert!(
            e.to_string()
                .starts_with("world `rect:0,0,1,1,5`, column 1: ")
        );
    }

    #[test]
    fn geometry() {
        let w = World::parse("rect:1,-1,2,1;circle:0,3,0.5").unwrap();
        let c = w.nearest(0.0, 0.0, 0.2).unwrap();
        assert!((c.clearance - 0.8).abs() < 1e-12 && c.x == 1.0 && c.y == 0.0);
        assert!(!w.collides(0.79, 0.0, 0.2));
        assert!(w.collides(0.81, 0.0, 0.2));
        assert!(w.collides(0.0, 2.4, 0.2));
        assert!(!w.collides(0.0, 2.2, 0.2));
        assert!(w.collides(1.5, 0.0, 0.1), "inside a rect");
        assert!(World::empty().nearest(0.0, 0.0, 1.0).is_none());
    }
}
