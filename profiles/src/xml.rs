//! A small element tree built with quick-xml, with the source location of every element,
//! attribute and run of text.
//!
//! The typed profile readers work on this tree rather than on the event stream, so that they can
//! look up children in any order (OPRoS tools write them in any order) and report unknown ones.

use std::path::Path;

use quick_xml::events::{BytesCData, BytesDecl, BytesRef, BytesStart, BytesText, Event};
use quick_xml::reader::Reader;

use crate::diag::{Diags, LineIndex, Location};

/// An attribute with its unescaped value.
#[derive(Debug, Clone)]
pub(crate) struct Attr {
    pub name: String,
    pub value: String,
    pub loc: Location,
}

/// A run of non-whitespace character data directly inside an element.
#[derive(Debug, Clone)]
pub(crate) struct TextRun {
    /// Location of the first non-whitespace character.
    pub loc: Location,
    pub text: String,
    /// The run directly follows a comment (the `-->>` wart).
    pub after_comment: bool,
}

/// An element with everything inside it.
#[derive(Debug, Clone)]
pub(crate) struct Element {
    pub name: String,
    /// Location of the `<` of the start tag.
    pub loc: Location,
    pub attrs: Vec<Attr>,
    pub children: Vec<Element>,
    /// All character data directly inside the element, concatenated (entities resolved,
    /// line ends normalised).
    pub text: String,
    /// Location of the first non-whitespace character of `text`, or of the element.
    pub text_loc: Location,
    /// The non-whitespace runs of character data directly inside the element.
    pub runs: Vec<TextRun>,
    /// Whether the last thing read inside this element was a comment (parser state).
    last_was_comment: bool,
}

impl Element {
    /// The trimmed character data.
    pub(crate) fn trimmed_text(&self) -> &str {
        self.text.trim()
    }
}

/// A parsed XML document.
#[derive(Debug, Clone)]
pub(crate) struct Document {
    pub root: Element,
}

/// Deepest element nesting accepted (profiles nest about six levels).
pub(crate) const MAX_DEPTH: usize = 128;

/// Strips a UTF-8 byte order mark; returns the text and the number of bytes removed.
fn strip_bom(bytes: &[u8]) -> (&[u8], usize) {
    match bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]) {
        Some(rest) => (rest, 3),
        None => (bytes, 0),
    }
}

/// Parses `bytes` (the content of `path`) into an element tree.
///
/// Returns `None` when the document is not well-formed; the reason is in `diags` as an error at
/// its location. Recoverable oddities (no XML declaration, text after a comment, ...) are left to
/// the profile readers or reported here as warnings.
pub(crate) fn parse(path: &Path, bytes: &[u8], diags: &mut Diags) -> Option<Document> {
    let (bytes, _bom) = strip_bom(bytes);
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let lossy = String::from_utf8_lossy(&bytes[..e.valid_up_to()]).into_owned();
            let idx = LineIndex::new(&lossy);
            let loc = idx.location(path, &lossy, lossy.len());
            diags.error(
                &loc,
                "",
                format!(
                    "the file is not valid UTF-8 (byte 0x{:02X}); profiles are read as UTF-8, convert the file (e.g. `iconv -f EUC-KR -t UTF-8`)",
                    bytes[e.valid_up_to()]
                ),
            );
            return None;
        }
    };
    let mut reader = Reader::from_str(text);
    {
        let config = reader.config_mut();
        config.check_end_names = true;
        config.trim_text(false);
    }
    let mut tree = Tree {
        path,
        text,
        idx: LineIndex::new(text),
        stack: Vec::new(),
        root: None,
        seen_decl: false,
        seen_anything: false,
    };
    loop {
        let start = usize::try_from(reader.buffer_position()).unwrap_or(usize::MAX);
        let event = match reader.read_event() {
            Ok(ev) => ev,
            Err(e) => {
                let pos = usize::try_from(reader.error_position()).unwrap_or(start);
                let element = tree.open_name().to_string();
                diags.error(&tree.loc_at(pos), &element, format!("malformed XML: {e}"));
                return None;
            }
        };
        match event {
            Event::Decl(decl) => tree.declaration(&decl, start, diags),
            Event::Start(tag) => tree.start(&reader, &tag, start, diags)?,
            Event::Empty(tag) => tree.empty(&reader, &tag, start, diags)?,
            Event::End(_) => tree.end(),
            Event::Text(t) => tree.text(&t, start, diags)?,
            Event::CData(c) => tree.cdata(&c, start, diags)?,
            Event::GeneralRef(r) => tree.reference(&r, start, diags)?,
            Event::Comment(_) => tree.comment(),
            Event::PI(_) | Event::DocType(_) => tree.seen_anything = true,
            Event::Eof => {
                tree.eof(diags)?;
                break;
            }
        }
    }
    tree.finish(diags)
}

/// The element tree being built from quick-xml's events. A method returning `None` has
/// reported an error that ends the parse (the document is not well-formed).
struct Tree<'a> {
    path: &'a Path,
    text: &'a str,
    idx: LineIndex,
    /// The open elements, innermost last.
    stack: Vec<Element>,
    root: Option<Element>,
    seen_decl: bool,
    seen_anything: bool,
}

impl Tree<'_> {
    fn loc_at(&self, offset: usize) -> Location {
        self.idx.location(self.path, self.text, offset)
    }

    /// The name of the innermost open element (empty outside the root).
    fn open_name(&self) -> &str {
        self.stack.last().map(|el| el.name.as_str()).unwrap_or("")
    }

    fn declaration(&mut self, decl: &BytesDecl<'_>, start: usize, diags: &mut Diags) {
        if self.seen_anything {
            diags.warn(
                &self.loc_at(start),
                "?xml",
                "the XML declaration is not at the start of the file",
            );
        }
        self.seen_decl = true;
        if let Some(Ok(enc)) = decl.encoding() {
            let enc = String::from_utf8_lossy(&enc).to_ascii_lowercase();
            if enc != "utf-8" && enc != "utf8" && enc != "us-ascii" && enc != "ascii" {
                diags.warn(
                    &self.loc_at(start),
                    "?xml",
                    format!(
                        "the declaration names encoding '{enc}' but the content is valid UTF-8 and is read as UTF-8"
                    ),
                );
            }
        }
    }

    /// A second root element ends the parse.
    fn check_single_root(
        &self,
        tag: &BytesStart<'_>,
        start: usize,
        diags: &mut Diags,
    ) -> Option<()> {
        if self.stack.is_empty() && self.root.is_some() {
            diags.error(
                &self.loc_at(start),
                &tag_name(tag),
                "a second root element; a profile has exactly one",
            );
            return None;
        }
        Some(())
    }

    fn start(
        &mut self,
        reader: &Reader<&[u8]>,
        tag: &BytesStart<'_>,
        start: usize,
        diags: &mut Diags,
    ) -> Option<()> {
        self.seen_anything = true;
        if self.stack.len() >= MAX_DEPTH {
            diags.error(
                &self.loc_at(start),
                &tag_name(tag),
                format!("elements are nested deeper than {MAX_DEPTH} levels"),
            );
            return None;
        }
        self.check_single_root(tag, start, diags)?;
        let el = open_element(reader, tag, start, &|o| self.loc_at(o), diags)?;
        self.stack.push(el);
        Some(())
    }

    fn empty(
        &mut self,
        reader: &Reader<&[u8]>,
        tag: &BytesStart<'_>,
        start: usize,
        diags: &mut Diags,
    ) -> Option<()> {
        self.seen_anything = true;
        self.check_single_root(tag, start, diags)?;
        let el = open_element(reader, tag, start, &|o| self.loc_at(o), diags)?;
        close_element(el, &mut self.stack, &mut self.root);
        Some(())
    }

    fn end(&mut self) {
        // quick-xml has checked that the name matches.
        if let Some(el) = self.stack.pop() {
            close_element(el, &mut self.stack, &mut self.root);
        }
    }

    fn text(&mut self, t: &BytesText<'_>, start: usize, diags: &mut Diags) -> Option<()> {
        let raw: &[u8] = t;
        let content = t
            .xml10_content()
            .map(|c| c.into_owned())
            .unwrap_or_else(|_| String::from_utf8_lossy(raw).into_owned());
        let first_non_ws = raw.iter().position(|b| !b.is_ascii_whitespace());
        let loc = first_non_ws.map(|i| self.loc_at(start + i));
        match self.stack.last_mut() {
            Some(el) => {
                if let Some(loc) = loc {
                    if el.runs.is_empty() {
                        el.text_loc = loc.clone();
                    }
                    el.runs.push(TextRun {
                        loc,
                        text: content.trim().to_string(),
                        after_comment: el.last_was_comment,
                    });
                }
                el.text.push_str(&content);
                el.last_was_comment = false;
                Some(())
            }
            None => match loc {
                Some(loc) => {
                    diags.error(
                        &loc,
                        self.root.as_ref().map(|r| r.name.as_str()).unwrap_or(""),
                        format!(
                            "text '{}' outside the root element",
                            shorten(content.trim())
                        ),
                    );
                    None
                }
                None => Some(()),
            },
        }
    }

    fn cdata(&mut self, c: &BytesCData<'_>, start: usize, diags: &mut Diags) -> Option<()> {
        self.seen_anything = true;
        let content = String::from_utf8_lossy(c).into_owned();
        let loc = self.loc_at(start);
        let Some(el) = self.stack.last_mut() else {
            diags.error(&loc, "", "CDATA outside the root element");
            return None;
        };
        if !content.trim().is_empty() {
            if el.runs.is_empty() {
                el.text_loc = loc.clone();
            }
            el.runs.push(TextRun {
                loc,
                text: content.trim().to_string(),
                after_comment: false,
            });
        }
        el.text.push_str(&content);
        el.last_was_comment = false;
        Some(())
    }

    fn reference(&mut self, r: &BytesRef<'_>, start: usize, diags: &mut Diags) -> Option<()> {
        let name = String::from_utf8_lossy(r).into_owned();
        let resolved: Option<String> = match r.resolve_char_ref() {
            Ok(Some(ch)) => Some(ch.to_string()),
            Ok(None) => quick_xml::escape::resolve_predefined_entity(&name).map(str::to_string),
            Err(_) => None,
        };
        let loc = self.loc_at(start);
        let Some(el) = self.stack.last_mut() else {
            diags.error(
                &loc,
                "",
                format!("entity reference '&{name};' outside the root element"),
            );
            return None;
        };
        let value = match resolved {
            Some(v) => v,
            None => {
                diags.error(
                    &loc,
                    &el.name,
                    format!("unknown entity or character reference '&{name};'"),
                );
                format!("&{name};")
            }
        };
        if el.runs.is_empty() {
            el.text_loc = loc.clone();
        }
        el.runs.push(TextRun {
            loc,
            text: value.clone(),
            after_comment: el.last_was_comment,
        });
        el.text.push_str(&value);
        el.last_was_comment = false;
        Some(())
    }

    fn comment(&mut self) {
        self.seen_anything = true;
        if let Some(el) = self.stack.last_mut() {
            el.last_was_comment = true;
        }
    }

    /// The end of the file: every element must be closed.
    fn eof(&self, diags: &mut Diags) -> Option<()> {
        let Some(open) = self.stack.last() else {
            return Some(());
        };
        diags.error(
            &self.loc_at(self.text.len()),
            &open.name,
            format!(
                "malformed XML: the file ends before <{}> (opened at {}:{}) is closed",
                open.name, open.loc.line, open.loc.column
            ),
        );
        None
    }

    fn finish(self, diags: &mut Diags) -> Option<Document> {
        let Some(root) = self.root else {
            diags.error(
                &Location::new(self.path, 1, 1),
                "",
                "the file contains no XML element",
            );
            return None;
        };
        if !self.seen_decl {
            diags.warn(
                &Location::new(self.path, 1, 1),
                "?xml",
                "no XML declaration (<?xml version=\"1.0\" encoding=\"UTF-8\"?>); the file is read as UTF-8",
            );
        }
        Some(Document { root })
    }
}

fn tag_name(tag: &BytesStart<'_>) -> String {
    String::from_utf8_lossy(tag.local_name().as_ref()).into_owned()
}

fn open_element(
    reader: &Reader<&[u8]>,
    tag: &BytesStart<'_>,
    start: usize,
    loc_at: &dyn Fn(usize) -> Location,
    diags: &mut Diags,
) -> Option<Element> {
    let name = tag_name(tag);
    let name_len = tag.name().as_ref().len();
    let loc = loc_at(start);
    let raw = tag.attributes_raw();
    let raw_base = start + 1 + name_len;
    let mut cursor = 0usize;
    let mut attrs = Vec::new();
    for attr in tag.attributes() {
        let attr = match attr {
            Ok(a) => a,
            Err(e) => {
                diags.error(&loc, &name, format!("malformed XML attribute: {e}"));
                return None;
            }
        };
        let key = attr.key.as_ref();
        let key_pos = find(raw, key, cursor).unwrap_or(cursor);
        cursor = key_pos + key.len() + attr.value.len() + 2;
        let attr_name = String::from_utf8_lossy(attr.key.local_name().as_ref()).into_owned();
        let attr_loc = loc_at(raw_base + key_pos);
        let value = match attr.decode_and_unescape_value(reader.decoder()) {
            Ok(v) => v.into_owned(),
            Err(e) => {
                diags.error(&attr_loc, &name, format!("attribute '{attr_name}': {e}"));
                String::from_utf8_lossy(&attr.value).into_owned()
            }
        };
        attrs.push(Attr {
            name: attr_name,
            value,
            loc: attr_loc,
        });
    }
    Some(Element {
        name,
        text_loc: loc.clone(),
        loc,
        attrs,
        children: Vec::new(),
        text: String::new(),
        runs: Vec::new(),
        last_was_comment: false,
    })
}

fn close_element(el: Element, stack: &mut [Element], root: &mut Option<Element>) {
    match stack.last_mut() {
        Some(parent) => {
            parent.children.push(el);
            parent.last_was_comment = false;
        }
        None => *root = Some(el),
    }
}

fn find(haystack: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    if needle.is_empty() || from > haystack.len() {
        return None;
    }
    haystack[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .map(|p| p + from)
}

/// A short, single-line rendering of user text for messages.
pub(crate) fn shorten(s: &str) -> String {
    let one_line: String = s
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if one_line.chars().count() > 40 {
        let mut out: String = one_line.chars().take(40).collect();
        out.push('…');
        out
    } else {
        one_line
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diag::Diagnostic;

    fn parse_str(s: &str) -> (Option<Document>, Vec<Diagnostic>) {
        let mut d = Diags::default();
        let doc = parse(Path::new("t.xml"), s.as_bytes(), &mut d);
        (doc, d.into_vec())
    }

    #[test]
    fn elements_attributes_and_text_have_locations() {
        let src =
            "<?xml version=\"1.0\"?>\n<a>\n\t<b x=\"1\" y='&lt;2'>hi &amp; bye</b>\n  <c/>\n</a>\n";
        let (doc, diags) = parse_str(src);
        assert!(diags.is_empty(), "{diags:?}");
        let root = doc.unwrap().root;
        assert_eq!(root.name, "a");
        assert_eq!((root.loc.line, root.loc.column), (2, 1));
        let b = &root.children[0];
        assert_eq!((b.loc.line, b.loc.column), (3, 2));
        assert_eq!(b.attrs[0].name, "x");
        assert_eq!((b.attrs[0].loc.line, b.attrs[0].loc.column), (3, 5));
        assert_eq!(b.attrs[1].value, "<2");
        assert_eq!((b.attrs[1].loc.line, b.attrs[1].loc.column), (3, 11));
        assert_eq!(b.trimmed_text(), "hi & bye");
        assert_eq!((b.text_loc.line, b.text_loc.column), (3, 21));
        let c = &root.children[1];
        assert_eq!((c.loc.line, c.loc.column), (4, 3));
    }

    #[test]
    fn text_after_comment_is_flagged() {
        let src = "<?xml version=\"1.0\"?>\n<a>\n  <!-- c -->>\n</a>";
        let (doc, diags) = parse_str(src);
        assert!(diags.is_empty());
        let root = doc.unwrap().root;
        assert_eq!(root.runs.len(), 1);
        assert_eq!(root.runs[0].text, ">");
        assert!(root.runs[0].after_comment);
        assert_eq!((root.runs[0].loc.line, root.runs[0].loc.column), (3, 13));
    }

    #[test]
    fn missing_declaration_is_a_warning() {
        let (doc, diags) = parse_str("<a/>");
        assert!(doc.is_some());
        assert_eq!(diags.len(), 1);
        assert_eq!(diags[0].element, "?xml");
        assert!(!diags[0].is_error());
    }

    #[test]
    fn mismatched_end_tag_is_an_error_at_its_location() {
        let (doc, diags) = parse_str("<?xml version=\"1.0\"?>\n<a>\n  <b></c>\n</a>");
        assert!(doc.is_none());
        assert_eq!(diags.len(), 1);
        let d = &diags[0];
        assert!(d.is_error());
        assert_eq!((d.location.line, d.location.column), (3, 6));
        assert_eq!(d.element, "b");
        assert!(d.message.starts_with("malformed XML"), "{}", d.message);
    }

    #[test]
    fn unclosed_element_at_eof() {
        let (doc, diags) = parse_str("<?xml version=\"1.0\"?>\n<a>\n  <b>\n");
        assert!(doc.is_none());
        assert_eq!(diags[0].element, "b");
        assert!(
            diags[0].message.contains("opened at 3:3"),
            "{}",
            diags[0].message
        );
    }

    #[test]
    fn invalid_utf8_is_reported_not_panicking() {
        let mut d = Diags::default();
        let doc = parse(Path::new("t.xml"), b"<a>\n\xC0\xAF</a>", &mut d);
        assert!(doc.is_none());
        let v = d.into_vec();
        assert_eq!((v[0].location.line, v[0].location.column), (2, 1));
    }

    #[test]
    fn two_roots_and_outside_text_are_errors() {
        let (doc, diags) = parse_str("<?xml version=\"1.0\"?><a/><b/>");
        assert!(doc.is_none());
        assert!(diags[0].message.contains("second root"));
        let (doc, diags) = parse_str("<?xml version=\"1.0\"?><a/>junk");
        assert!(doc.is_none());
        assert!(diags[0].message.contains("outside the root"));
    }

    #[test]
    fn deep_nesting_is_refused() {
        let src = "<a>".repeat(MAX_DEPTH + 1);
        let (doc, diags) = parse_str(&src);
        assert!(doc.is_none());
        assert!(diags[0].message.contains("nested deeper than 128"));
        assert_eq!(diags[0].location.column, 3 * MAX_DEPTH as u32 + 1);
    }

    #[test]
    fn unknown_entity_is_an_error_but_parsing_continues() {
        let (doc, diags) = parse_str("<?xml version=\"1.0\"?><a>x&nbsp;y</a>");
        assert!(doc.is_some());
        assert!(diags[0].is_error());
        assert!(diags[0].message.contains("&nbsp;"));
    }
}
