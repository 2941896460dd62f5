//! Loading profile files and what they reference, each file once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use crate::diag::{Diags, Location};
use crate::model::Profile;
use crate::parse::{self, Resolver};
use crate::xml;

/// Profiles larger than this are refused (they are hand-written XML of a few kilobytes).
pub const MAX_PROFILE_BYTES: u64 = 16 * 1024 * 1024;

/// A loaded profile file.
#[derive(Debug)]
pub(crate) struct Loaded {
    /// The path as it was named (for messages).
    pub path: PathBuf,
    /// The canonical path (for identity).
    pub canonical: PathBuf,
    pub profile: Profile,
}

enum Entry {
    /// Being read (a reference back to it comes from inside it).
    Loading,
    /// Read; `None` if it could not be read or parsed (the errors are already reported).
    Done(Option<Rc<Loaded>>),
}

/// Loads files, caching them by canonical path so that each is parsed and reported once.
#[derive(Default)]
pub(crate) struct Loader {
    cache: HashMap<PathBuf, Entry>,
}

impl Loader {
    /// Loads `path`. `referrer` is the location and element of the reference that named it, if
    /// any (errors are reported there).
    pub(crate) fn load(
        &mut self,
        path: &Path,
        referrer: Option<(&Location, &str)>,
        diags: &mut Diags,
    ) -> Option<Rc<Loaded>> {
        let (path, canonical) = locate(path, referrer, diags)?;
        match self.cache.get(&canonical) {
            Some(Entry::Done(l)) => return l.clone(),
            Some(Entry::Loading) => return None,
            None => {}
        }
        self.cache.insert(canonical.clone(), Entry::Loading);
        let loaded = self.read(&path, &canonical, referrer, diags).map(Rc::new);
        self.cache.insert(canonical, Entry::Done(loaded.clone()));
        loaded
    }

    fn read(
        &mut self,
        path: &Path,
        canonical: &Path,
        referrer: Option<(&Location, &str)>,
        diags: &mut Diags,
    ) -> Option<Loaded> {
        let report = |diags: &mut Diags, msg: String| match referrer {
            Some((loc, el)) => diags.error(loc, el, msg),
            None => diags.error(&Location::file(path), "", msg),
        };
        match std::fs::metadata(path) {
            Ok(m) if m.is_dir() => {
                report(
                    diags,
                    format!("'{}' is a directory, not a profile", path.display()),
                );
                return None;
            }
            Ok(m) if m.len() > MAX_PROFILE_BYTES => {
                report(
                    diags,
                    format!(
                        "'{}' is {} bytes; a profile is at most {MAX_PROFILE_BYTES}",
                        path.display(),
                        m.len()
                    ),
                );
                return None;
            }
            _ => {}
        }
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) => {
                report(diags, format!("cannot read '{}': {e}", path.display()));
                return None;
            }
        };
        let doc = xml::parse(path, &bytes, diags)?;
        let dir = path.parent().unwrap_or(Path::new("")).to_path_buf();
        let mut resolver = FileResolver {
            loader: self,
            dir,
            self_path: canonical.to_path_buf(),
            structs: Vec::new(),
            beside: Vec::new(),
        };
        let profile = parse::read_profile(&doc, diags, &mut resolver)?;
        Some(Loaded {
            path: path.to_path_buf(),
            canonical: canonical.to_path_buf(),
            profile,
        })
    }
}

/// Finds the file: as named, or by a case-insensitive match in its directory (profiles written on
/// Windows often differ in case from the files).
fn locate(
    path: &Path,
    referrer: Option<(&Location, &str)>,
    diags: &mut Diags,
) -> Option<(PathBuf, PathBuf)> {
    match std::fs::canonicalize(path) {
        Ok(c) => Some((path.to_path_buf(), c)),
        Err(e) => {
            if let (Some(dir), Some(name)) =
                (path.parent(), path.file_name().and_then(|n| n.to_str()))
            {
                let dir_for_read = if dir.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    dir
                };
                if let Ok(entries) = std::fs::read_dir(dir_for_read) {
                    let found = entries
                        .filter_map(Result::ok)
                        .filter_map(|e| e.file_name().into_string().ok())
                        .find(|n| n.eq_ignore_ascii_case(name));
                    if let Some(found) = found {
                        let actual = dir.join(&found);
                        if let Ok(c) = std::fs::canonicalize(&actual) {
                            let (loc, el) = match referrer {
                                Some((l, el)) => (l.clone(), el),
                                None => (Location::file(path), ""),
                            };
                            diags.warn(
                                &loc,
                                el,
                                format!("'{name}' does not exist; using '{found}', which differs only in case"),
                            );
                            return Some((actual, c));
                        }
                    }
                }
            }
            let msg = format!("cannot find '{}': {e}", path.display());
            match referrer {
                Some((loc, el)) => diags.error(loc, el, msg),
                None => diags.error(&Location::file(path), "", msg),
            }
            None
        }
    }
}

/// Resolves the references of one file being read.
struct FileResolver<'a> {
    loader: &'a mut Loader,
    dir: PathBuf,
    self_path: PathBuf,
    /// Struct names of the file's `data_type_list`.
    structs: Vec<String>,
    /// Struct names found beside the file (reported once each).
    beside: Vec<String>,
}

impl Resolver for FileResolver<'_> {
    fn resolve(&self, reference: &str) -> PathBuf {
        parse::resolve_reference(&self.dir, reference)
    }

    fn data_type_refs(&mut self, refs: &[(String, Location)], diags: &mut Diags) -> Vec<PathBuf> {
        let mut out = Vec::new();
        for (r, loc) in refs {
            let path = self.resolve(r);
            if let Some(l) = self.loader.load(&path, Some((loc, "reference")), diags) {
                match &l.profile {
                    Profile::DataType(d) => {
                        self.structs
                            .extend(d.structs.iter().map(|s| s.name.clone()));
                    }
                    other => diags.error(
                        loc,
                        "reference",
                        format!("'{r}' is a {}, not a data type profile", other.kind()),
                    ),
                }
            }
            out.push(path);
        }
        out
    }

    fn is_struct(&mut self, name: &str, at: &Location, element: &str, diags: &mut Diags) -> bool {
        if self.structs.iter().any(|s| s == name) || self.beside.iter().any(|s| s == name) {
            return true;
        }
        // OPRoS samples name struct types without listing their data type profile; accept a
        // data type profile named after the struct beside the referring file, and say so.
        let plain = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_alphanumeric() || c == '_' || c == ':');
        if !plain {
            return false;
        }
        let file = format!("{}.xml", name.replace("::", "_"));
        let candidate = self.dir.join(&file);
        let Ok(canonical) = std::fs::canonicalize(&candidate) else {
            return false;
        };
        if canonical == self.self_path {
            return false;
        }
        let Some(l) = self.loader.load(&candidate, Some((at, element)), diags) else {
            return false;
        };
        let Profile::DataType(d) = &l.profile else {
            return false;
        };
        if !d.structs.iter().any(|s| s.name == name) {
            return false;
        }
        diags.warn(
            at,
            element,
            format!(
                "struct '{name}' is taken from {file} beside this profile, which does not list it; add <data_type_list><reference>{file}</reference></data_type_list>"
            ),
        );
        self.beside.push(name.to_string());
        true
    }

    fn service_ref(
        &mut self,
        reference: &str,
        type_name: &str,
        at: &Location,
        diags: &mut Diags,
    ) -> Option<PathBuf> {
        let path = self.resolve(reference);
        let l = self.loader.load(&path, Some((at, "reference")), diags)?;
        match &l.profile {
            Profile::ServicePortType(s) => {
                if s.type_name != type_name {
                    diags.warn(
                        at,
                        "reference",
                        format!(
                            "'{reference}' declares service type '{}', but the port's type is '{type_name}'",
                            s.type_name
                        ),
                    );
                }
                Some(l.path.clone())
            }
            other => {
                diags.error(
                    at,
                    "reference",
                    format!(
                        "'{reference}' is a {}, not a service port type profile",
                        other.kind()
                    ),
                );
                None
            }
        }
    }
}
