//! Reading the fields of one element: attributes and child elements (both forms are accepted
//! everywhere), and the one report of everything an element holds that no reader asked for.
//!
//! Every reader opens a [`Fields`] on its element, asks for what it knows, and ends with
//! [`Fields::finish`] (or [`Fields::finish_text`] where the element's text is its value): what
//! was not read is reported there, once, as "not a known element" / "unknown attribute", and
//! the graphical tools' own elements are skipped silently.

use std::time::Duration;

use crate::diag::{Diags, Location};
use crate::xml::{Attr, Element, shorten};

/// Elements written by the OPRoS graphical tools: accepted and ignored wherever they appear.
pub(crate) const TOOL_ELEMENTS: &[&str] = &[
    "layout",
    "id",
    "bend_points",
    "port_layouts",
    "copyright",
    "execution_environment",
    "version",
    "app_domain",
    "subcomponentview",
    "export_portview",
];

/// A value read from an attribute or a child element.
#[derive(Debug, Clone)]
pub(super) struct Value {
    /// The trimmed text.
    pub text: String,
    /// Where it is written.
    pub loc: Location,
    /// The element to name in a diagnostic (the child, or the attribute's element).
    pub element: String,
}

impl Value {
    /// `parse` applied to the text; when it gives nothing, an error at the value whose message
    /// `expected` builds from the (shortened) text.
    pub(super) fn parse<T>(
        &self,
        diags: &mut Diags,
        parse: impl FnOnce(&str) -> Option<T>,
        expected: impl FnOnce(&str) -> String,
    ) -> Option<T> {
        let parsed = parse(&self.text);
        if parsed.is_none() {
            diags.error(&self.loc, &self.element, expected(&shorten(&self.text)));
        }
        parsed
    }

    /// The text as a count of at least 1 and at most `max` (`what` names it in the error,
    /// `why_max` says why the maximum).
    pub(super) fn positive(
        &self,
        what: &str,
        max: u32,
        why_max: &str,
        diags: &mut Diags,
    ) -> Option<u32> {
        match self.text.trim().parse::<u64>() {
            Ok(0) => {
                diags.error(
                    &self.loc,
                    &self.element,
                    format!("{what} must be at least 1"),
                );
                None
            }
            Ok(n) if n > u64::from(max) => {
                diags.error(
                    &self.loc,
                    &self.element,
                    format!("{what} {n} is more than {max}: {why_max}"),
                );
                None
            }
            Ok(n) => u32::try_from(n).ok(),
            Err(_) => {
                diags.error(
                    &self.loc,
                    &self.element,
                    format!("{what} '{}' is not a positive integer", shorten(&self.text)),
                );
                None
            }
        }
    }
}

/// Tracks which children and attributes of an element were read, to report the rest.
pub(super) struct Fields<'a> {
    el: &'a Element,
    used_children: Vec<bool>,
    used_attrs: Vec<bool>,
}

impl<'a> Fields<'a> {
    pub(super) fn new(el: &'a Element) -> Self {
        Fields {
            el,
            used_children: vec![false; el.children.len()],
            used_attrs: vec![false; el.attrs.len()],
        }
    }

    /// The first child named `name`; further ones are reported and ignored.
    pub(super) fn child(&mut self, name: &str, diags: &mut Diags) -> Option<&'a Element> {
        let mut first = None;
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
                if first.is_none() {
                    first = Some(c);
                } else {
                    diags.warn(
                        &c.loc,
                        name,
                        format!(
                            "appears more than once in <{}>; the first one is used",
                            self.el.name
                        ),
                    );
                }
            }
        }
        first
    }

    /// Every child named `name`.
    pub(super) fn children(&mut self, name: &str) -> Vec<&'a Element> {
        let mut out = Vec::new();
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
                out.push(c);
            }
        }
        out
    }

    /// The attribute `name` (attributes only).
    pub(super) fn attr(&mut self, name: &str) -> Option<&'a Attr> {
        let i = self.el.attrs.iter().position(|a| a.name == name)?;
        self.used_attrs[i] = true;
        Some(&self.el.attrs[i])
    }

    /// Marks the children and attributes named `name` as read (accepted without meaning).
    pub(super) fn ignore(&mut self, name: &str) {
        for (i, c) in self.el.children.iter().enumerate() {
            if c.name == name {
                self.used_children[i] = true;
            }
        }
        for (i, a) in self.el.attrs.iter().enumerate() {
            if a.name == name {
                self.used_attrs[i] = true;
            }
        }
    }

    /// An attribute or child element `name` (both forms are accepted everywhere).
    pub(super) fn value(&mut self, name: &str, diags: &mut Diags) -> Option<Value> {
        let attr = self.attr(name).map(|a| Value {
            text: a.value.trim().to_string(),
            loc: a.loc.clone(),
            element: self.el.name.clone(),
        });
        let child = self.child(name, diags).map(|c| Value {
            text: leaf_text(c, diags),
            loc: c.loc.clone(),
            element: c.name.clone(),
        });
        match (attr, child) {
            (Some(a), Some(c)) => {
                if a.text != c.text {
                    diags.warn(
                        &c.loc,
                        name,
                        format!(
                            "'{name}' is given both as an attribute ('{}') and as an element ('{}'); the attribute is used",
                            shorten(&a.text),
                            shorten(&c.text)
                        ),
                    );
                }
                Some(a)
            }
            (a, c) => a.or(c),
        }
    }

    /// A value that must be present and non-empty.
    pub(super) fn required(&mut self, name: &str, diags: &mut Diags) -> Option<Value> {
        match self.value(name, diags) {
            Some(v) if !v.text.is_empty() => Some(v),
            Some(v) => {
                diags.error(&v.loc, &v.element, "is empty");
                None
            }
            None => {
                diags.error(&self.el.loc, &self.el.name, format!("has no <{name}>"));
                None
            }
        }
    }

    /// Reports every child and attribute that was not read, and stray text.
    pub(super) fn finish(self, diags: &mut Diags) {
        self.report_unread(diags);
        stray_text(self.el, diags);
    }

    /// Reports every child and attribute that was not read, for an element whose text is its
    /// value (`property`, `item`, `policy_param`).
    pub(super) fn finish_text(self, diags: &mut Diags) {
        self.report_unread(diags);
    }

    /// The one report of what an element holds that no reader asked for.
    fn report_unread(&self, diags: &mut Diags) {
        for (i, c) in self.el.children.iter().enumerate() {
            if self.used_children[i] || TOOL_ELEMENTS.contains(&c.name.as_str()) {
                continue;
            }
            match c.name.as_str() {
                "fsm" | "coordination" | "monitoring" => diags.warn(
                    &c.loc,
                    &c.name,
                    "is an OPRoS feature this platform does not support; ignored",
                ),
                _ => diags.warn(
                    &c.loc,
                    &c.name,
                    format!("is not a known element of <{}>; ignored", self.el.name),
                ),
            }
        }
        for (i, a) in self.el.attrs.iter().enumerate() {
            if !self.used_attrs[i] {
                diags.warn(
                    &a.loc,
                    &self.el.name,
                    format!("unknown attribute '{}'; ignored", a.name),
                );
            }
        }
    }
}

/// Reports character data inside an element that holds only elements.
fn stray_text(el: &Element, diags: &mut Diags) {
    for run in &el.runs {
        if run.after_comment {
            diags.warn(
                &run.loc,
                &el.name,
                format!(
                    "stray text '{}' after a comment (a comment closed with '-->{}'?); ignored",
                    shorten(&run.text),
                    shorten(&run.text)
                ),
            );
        } else {
            diags.warn(
                &run.loc,
                &el.name,
                format!("unexpected text '{}'; ignored", shorten(&run.text)),
            );
        }
    }
}

/// The trimmed text of an element that should hold only text.
pub(super) fn leaf_text(el: &Element, diags: &mut Diags) -> String {
    for c in &el.children {
        diags.warn(
            &c.loc,
            &c.name,
            format!(
                "is unexpected inside <{}>, which holds text; ignored",
                el.name
            ),
        );
    }
    el.trimmed_text().to_string()
}

/// Parses a duration in milliseconds: `200`, `0.5`, `12.25`, optionally followed by `ms`.
pub(crate) fn parse_ms(s: &str) -> Result<Duration, String> {
    let t = s.trim();
    let t = t.strip_suffix("ms").map(str::trim_end).unwrap_or(t);
    if t.is_empty() {
        return Err("is empty".into());
    }
    if t.starts_with('-') {
        return Err(format!("'{t}' is negative"));
    }
    let (int, frac) = match t.split_once('.') {
        Some((i, f)) => (i, f),
        None => (t, ""),
    };
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(format!("'{}' is not a number of milliseconds", shorten(t)));
    }
    if frac.len() > 6 {
        return Err(format!("'{t}' is finer than 1 ns"));
    }
    let ms: u64 = if int.is_empty() {
        0
    } else {
        int.parse()
            .map_err(|_| format!("'{}' is too large", shorten(t)))?
    };
    let mut frac_ns: u64 = 0;
    for (i, b) in frac.bytes().enumerate() {
        frac_ns += u64::from(b - b'0') * 10u64.pow(5 - u32::try_from(i).unwrap_or(5));
    }
    let ns = ms
        .checked_mul(1_000_000)
        .and_then(|n| n.checked_add(frac_ns))
        .ok_or_else(|| format!("'{}' is too large", shorten(t)))?;
    Ok(Duration::from_nanos(ns))
}
/// Formats a duration the way profiles write it (ms), with finer units when needed.
pub fn fmt_duration(d: Duration) -> String {
    let ns = d.as_nanos();
    if ns.is_multiple_of(1_000_000) {
        format!("{} ms", ns / 1_000_000)
    } else if ns.is_multiple_of(1_000) {
        format!("{} us", ns / 1_000)
    } else {
        format!("{ns} ns")
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn parse_ms_accepts_fractions() {
        assert_eq!(parse_ms("200"), Ok(Duration::from_millis(200)));
        assert_eq!(parse_ms(" 0.5 "), Ok(Duration::from_micros(500)));
        assert_eq!(parse_ms("1.000001"), Ok(Duration::from_nanos(1_000_001)));
        assert_eq!(parse_ms(".25"), Ok(Duration::from_micros(250)));
        assert_eq!(parse_ms("10ms"), Ok(Duration::from_millis(10)));
        assert!(parse_ms("-1").is_err());
        assert!(parse_ms("1e3").is_err());
        assert!(parse_ms("0.0000001").is_err());
        assert!(parse_ms("99999999999999999999").is_err());
        assert!(parse_ms(".").is_err());
    }

    #[test]
    fn fmt_duration_picks_units() {
        assert_eq!(fmt_duration(Duration::from_millis(200)), "200 ms");
        assert_eq!(fmt_duration(Duration::from_micros(500)), "500 us");
        assert_eq!(fmt_duration(Duration::from_nanos(7)), "7 ns");
    }

    #[test]
    fn tool_elements_are_ignored_and_unknown_ones_warned() {
        let (_, d) = super::super::component_for_test(
            "<execution_semantics><type>passive</type></execution_semantics>\
             <layout>1,2</layout><id>abc</id><copyright><x/></copyright><version>1</version><gizmo/>",
        );
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(d[0].element, "gizmo");
    }
}
