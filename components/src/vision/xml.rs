//! A small element tree over quick-xml, enough for OpenCV's `FileStorage` XML: elements, their
//! `type_id` attribute and the runs of text inside them, each with its byte offset in the source
//! so that a semantic error can name line and column.

use quick_xml::events::{BytesStart, Event};
use quick_xml::reader::Reader;

/// Deepest nesting accepted (a cascade nests six levels).
const MAX_DEPTH: usize = 64;

/// A run of character data directly inside an element.
#[derive(Debug, Clone)]
pub(crate) struct TextRun {
    /// Byte offset of the run's first byte in the source.
    pub offset: usize,
    /// The run as written (numbers carry no entities; references are resolved into runs of
    /// their own).
    pub text: String,
}

/// An element with everything inside it.
#[derive(Debug, Clone)]
pub(crate) struct Element {
    pub name: String,
    /// Byte offset of the `<` of the start tag.
    pub offset: usize,
    /// The `type_id` attribute, if any (OpenCV marks the cascade node with it).
    pub type_id: Option<String>,
    pub children: Vec<Element>,
    pub runs: Vec<TextRun>,
}

impl Element {
    /// The first child named `name`.
    pub(crate) fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    /// Whitespace-separated tokens of the element's text, each with its byte offset.
    pub(crate) fn tokens(&self) -> impl Iterator<Item = (usize, &str)> {
        self.runs.iter().flat_map(|run| {
            let base = run.offset;
            let s = run.text.as_str();
            s.split_ascii_whitespace().map(move |tok| {
                // `tok` is a sub-slice of `s`: its offset is the pointer difference.
                let at = tok.as_ptr() as usize - s.as_ptr() as usize;
                (base + at, tok)
            })
        })
    }

    /// Offset of the first non-whitespace character of the text, or of the element.
    pub(crate) fn text_offset(&self) -> usize {
        self.tokens().next().map(|(o, _)| o).unwrap_or(self.offset)
    }
}

/// A document that is not well-formed XML.
#[derive(Debug, Clone)]
pub(crate) struct XmlError {
    pub offset: usize,
    pub message: String,
}

fn err(offset: usize, message: impl Into<String>) -> XmlError {
    XmlError {
        offset,
        message: message.into(),
    }
}

fn open(tag: &BytesStart<'_>, offset: usize) -> Result<Element, XmlError> {
    let name = String::from_utf8_lossy(tag.name().as_ref()).into_owned();
    let mut type_id = None;
    for attr in tag.attributes() {
        let attr =
            attr.map_err(|e| err(offset, format!("malformed attribute in <{name}>: {e}")))?;
        if attr.key.as_ref() == b"type_id" {
            let value = attr
                .unescape_value()
                .map_err(|e| err(offset, format!("malformed attribute in <{name}>: {e}")))?;
            type_id = Some(value.into_owned());
        }
    }
    Ok(Element {
        name,
        offset,
        type_id,
        children: Vec::new(),
        runs: Vec::new(),
    })
}

fn close(el: Element, stack: &mut [Element], root: &mut Option<Element>) {
    match stack.last_mut() {
        Some(parent) => parent.children.push(el),
        None => *root = Some(el),
    }
}

/// Parses `text` into its root element.
pub(crate) fn parse(text: &str) -> Result<Element, XmlError> {
    let mut reader = Reader::from_str(text);
    {
        let config = reader.config_mut();
        config.check_end_names = true;
        config.trim_text(false);
    }
    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        let start = usize::try_from(reader.buffer_position()).unwrap_or(usize::MAX);
        let event = reader.read_event().map_err(|e| {
            let pos = usize::try_from(reader.error_position()).unwrap_or(start);
            err(pos, format!("malformed XML: {e}"))
        })?;
        match event {
            Event::Start(tag) => {
                if stack.len() >= MAX_DEPTH {
                    return Err(err(
                        start,
                        format!("elements are nested deeper than {MAX_DEPTH} levels"),
                    ));
                }
                if stack.is_empty() && root.is_some() {
                    return Err(err(start, "a second root element"));
                }
                stack.push(open(&tag, start)?);
            }
            Event::Empty(tag) => {
                if stack.is_empty() && root.is_some() {
                    return Err(err(start, "a second root element"));
                }
                let el = open(&tag, start)?;
                close(el, &mut stack, &mut root);
            }
            Event::End(_) => {
                // quick-xml has checked that the end name matches the open element.
                if let Some(el) = stack.pop() {
                    close(el, &mut stack, &mut root);
                }
            }
            Event::Text(t) => {
                let raw = String::from_utf8_lossy(&t).into_owned();
                match stack.last_mut() {
                    Some(el) => el.runs.push(TextRun {
                        offset: start,
                        text: raw,
                    }),
                    None => {
                        if let Some(i) = raw.find(|c: char| !c.is_ascii_whitespace()) {
                            return Err(err(start + i, "text outside the root element"));
                        }
                    }
                }
            }
            Event::CData(c) => {
                let Some(el) = stack.last_mut() else {
                    return Err(err(start, "CDATA outside the root element"));
                };
                el.runs.push(TextRun {
                    // The content starts after `<![CDATA[`.
                    offset: start + 9,
                    text: String::from_utf8_lossy(&c).into_owned(),
                });
            }
            Event::GeneralRef(r) => {
                let name = String::from_utf8_lossy(&r).into_owned();
                let resolved = match r.resolve_char_ref() {
                    Ok(Some(ch)) => Some(ch.to_string()),
                    Ok(None) => {
                        quick_xml::escape::resolve_predefined_entity(&name).map(str::to_string)
                    }
                    Err(_) => None,
                };
                let Some(value) = resolved else {
                    return Err(err(
                        start,
                        format!("unknown entity or character reference '&{name};'"),
                    ));
                };
                let Some(el) = stack.last_mut() else {
                    return Err(err(start, "a reference outside the root element"));
                };
                el.runs.push(TextRun {
                    offset: start,
                    text: value,
                });
            }
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
            Event::Eof => {
                if let Some(open) = stack.last() {
                    return Err(err(
                        text.len(),
                        format!("the file ends before <{}> is closed", open.name),
                    ));
                }
                break;
            }
        }
    }
    root.ok_or_else(|| err(0, "the file contains no XML element"))
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.bytes().filter(|&b| b == b'\n').count() + 1;
    let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    let column = text[line_start..offset].chars().count() + 1;
    (line, column)
}
