//! Repeated runs: a cell's median is the median of its runs' medians, with their min–max
//! spread; ratios are taken per run (platform and baseline of the same run) and then their
//! median. Also how figures that may be +∞ (censored by lost samples) are written in JSON.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A figure over repeated runs: the median of the runs' values and their `[min, max]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Repeated {
    /// Median of the runs' values (+∞ when more than half are +∞).
    pub median: Option<f64>,
    /// `[min, max]` of the runs' values.
    pub spread: Option<[f64; 2]>,
}

/// The median and spread of `values` (+∞ sorts last; NaN values are ignored). For an even
/// count the median is the mean of the two middle values.
pub fn repeated(values: impl IntoIterator<Item = f64>) -> Repeated {
    let mut v: Vec<f64> = values.into_iter().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return Repeated::default();
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    };
    Repeated {
        median: Some(median),
        spread: Some([v[0], v[n - 1]]),
    }
}

/// A figure as JSON holds it: a number, or `"inf"` (JSON has no infinity).
#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Num {
    N(f64),
    S(String),
}

fn to_num(v: f64) -> Num {
    if v.is_infinite() {
        Num::S(if v > 0.0 { "inf" } else { "-inf" }.into())
    } else {
        Num::N(v)
    }
}

fn from_num<E: serde::de::Error>(n: Num) -> Result<f64, E> {
    match n {
        Num::N(v) => Ok(v),
        Num::S(s) if s == "inf" => Ok(f64::INFINITY),
        Num::S(s) if s == "-inf" => Ok(f64::NEG_INFINITY),
        Num::S(s) => Err(E::custom(format!(
            "expected a number or \"inf\", found \"{s}\""
        ))),
    }
}

/// Writes an `Option<f64>` figure that may be +∞ (as `"inf"`).
pub fn ser_inf<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    v.map(to_num).serialize(s)
}

/// Reads an `Option<f64>` figure: a number, `null` or `"inf"`.
pub fn de_inf<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Option::<Num>::deserialize(d)?.map(from_num).transpose()
}

/// As [`ser_inf`], for `Option<[f64; 2]>`.
pub fn ser_inf_pair<S: Serializer>(v: &Option<[f64; 2]>, s: S) -> Result<S::Ok, S::Error> {
    v.map(|[a, b]| [to_num(a), to_num(b)]).serialize(s)
}

/// As [`de_inf`], for `Option<[f64; 2]>`.
pub fn de_inf_pair<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    match Option::<[Num; 2]>::deserialize(d)? {
        None => Ok(None),
        Some([a, b]) => Ok(Some([from_num(a)?, from_num(b)?])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_spread_of_repeats() {
        let r = repeated([3.0, 1.0, 2.0]);
        assert_eq!(r.median, Some(2.0));
        assert_eq!(r.spread, Some([1.0, 3.0]));
        let r = repeated([1.0, f64::INFINITY, f64::INFINITY]);
        assert_eq!(r.median, Some(f64::INFINITY));
        assert_eq!(repeated([1.0, 3.0]).median, Some(2.0));
        assert_eq!(repeated([]).median, None);
    }

    #[test]
    fn infinite_figures_survive_json() {
        #[derive(Serialize, Deserialize)]
        struct T {
            #[serde(serialize_with = "ser_inf", deserialize_with = "de_inf")]
            a: Option<f64>,
            #[serde(serialize_with = "ser_inf_pair", deserialize_with = "de_inf_pair")]
            b: Option<[f64; 2]>,
        }
        let t = T {
            a: Some(f64::INFINITY),
            b: Some([0.5, f64::INFINITY]),
        };
        let j = serde_json::to_string(&t).unwrap();
        assert_eq!(j, r#"{"a":"inf","b":[0.5,"inf"]}"#);
        let back: T = serde_json::from_str(&j).unwrap();
        assert_eq!(back.a, Some(f64::INFINITY));
        assert_eq!(back.b, Some([0.5, f64::INFINITY]));
        let none: T = serde_json::from_str(r#"{"a":null,"b":null}"#).unwrap();
        assert!(none.a.is_none() && none.b.is_none());
    }
}
