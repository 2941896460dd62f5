//! Loading profile files and what they reference, each file once.
//!
//! A reference is looked for beside the file that names it; a reference naming a bare file
//! (`OneComp.xml`, no directory) that is not there is looked for in the component search path
//! ([`LoadOptions::component_path`]) as the OPRoS tools lay out a workspace: in each directory
//! `D` of the path, in order, `D/OneComp.xml`, `D/OneComp/profile/OneComp.xml`,
//! `D/OneComp/OneComp.xml`, then `D/*/profile/OneComp.xml` (a component directory named
//! otherwise, such as `OneComp_V1.0`; two of them are an error naming both). The first directory
//! with a match wins.
//!
//! Reads are bounded by the bytes read, not by what the file's metadata says: only regular
//! files are read (a FIFO, a device or a socket is refused before it is opened, and the file
//! is opened without blocking), and a file is read up to [`MAX_PROFILE_BYTES`] + 1 bytes.

use std::collections::HashMap;
use std::io::Read;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use crate::diag::{Diags, Location};
use crate::model::Profile;
use crate::parse::{self, Resolver};
use crate::xml;

/// Profiles larger than this are refused (they are hand-written XML of a few kilobytes).
pub const MAX_PROFILE_BYTES: u64 = 16 * 1024 * 1024;

/// How profiles and the files they reference are found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// Directories searched, in order, for a reference that names a bare file not found beside
    /// the profile naming it (the `opros` command line fills it from `--components DIR` and
    /// `OPROS_COMPONENT_PATH`). See the crate docs for the layouts found.
    pub component_path: Vec<PathBuf>,
}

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
    options: LoadOptions,
    /// A reference's path beside its profile → where the search path found it.
    found: HashMap<PathBuf, PathBuf>,
}

impl Loader {
    pub(crate) fn new(options: LoadOptions) -> Self {
        Loader {
            options,
            ..Loader::default()
        }
    }

    /// Loads `path`, a file named by the user or a reference already resolved (and found).
    /// `referrer` is the location and element of the reference that named it, if any (errors
    /// are reported there).
    pub(crate) fn load(
        &mut self,
        path: &Path,
        referrer: Option<(&Location, &str)>,
        diags: &mut Diags,
    ) -> Option<Rc<Loaded>> {
        self.load_ref(path, None, referrer, diags)
    }

    /// Loads the file a reference names: `path` is the reference resolved beside the referring
    /// profile, `reference` the text as written (a bare file name is also looked for in the
    /// search path).
    pub(crate) fn load_ref(
        &mut self,
        path: &Path,
        reference: Option<&str>,
        referrer: Option<(&Location, &str)>,
        diags: &mut Diags,
    ) -> Option<Rc<Loaded>> {
        let path = self
            .found
            .get(path)
            .cloned()
            .unwrap_or_else(|| path.to_path_buf());
        let (path, canonical) = self.locate(&path, reference, referrer, diags)?;
        match self.cache.get(&canonical) {
            Some(Entry::Done(l)) => return l.clone(),
            Some(Entry::Loading) => {
                // A reference back to a file still being read: the file itself, or one that
                // references it (a service port whose reference is its own component profile).
                let msg = format!(
                    "'{}' is the profile being read, or references it: a profile cannot reference itself",
                    path.display()
                );
                match referrer {
                    Some((loc, el)) => diags.error(loc, el, msg),
                    None => diags.error(&Location::file(&path), "", msg),
                }
                return None;
            }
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
        let bytes = match read_bounded(path) {
            Ok(b) => b,
            Err(msg) => {
                report(diags, msg);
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

    /// Finds the file: as named, by a case-insensitive match in its directory (profiles written
    /// on Windows often differ in case from the files), or, for a bare reference, in the search
    /// path. Returns the path to read and its canonical form.
    fn locate(
        &mut self,
        path: &Path,
        reference: Option<&str>,
        referrer: Option<(&Location, &str)>,
        diags: &mut Diags,
    ) -> Option<(PathBuf, PathBuf)> {
        let (loc, el) = match referrer {
            Some((l, el)) => (l.clone(), el),
            None => (Location::file(path), ""),
        };
        let err = match std::fs::canonicalize(path) {
            Ok(c) => return Some((path.to_path_buf(), c)),
            Err(e) => e,
        };
        if let Some((actual, c, found)) = case_insensitive(path) {
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default();
            diags.warn(
                &loc,
                el,
                format!("'{name}' does not exist; using '{found}', which differs only in case"),
            );
            return Some((actual, c));
        }
        let bare = reference.and_then(bare_file_name);
        if let Some(name) = bare {
            match search(&self.options.component_path, name) {
                Search::Found(actual) => {
                    if let Ok(c) = std::fs::canonicalize(&actual) {
                        self.found.insert(path.to_path_buf(), actual.clone());
                        return Some((actual, c));
                    }
                }
                Search::Ambiguous(dir, candidates) => {
                    let list: Vec<String> =
                        candidates.iter().map(|c| c.display().to_string()).collect();
                    diags.error(
                        &loc,
                        el,
                        format!(
                            "'{name}' is found more than once in {}: {}; reference one of them by its path",
                            dir.display(),
                            list.join(" and ")
                        ),
                    );
                    return None;
                }
                Search::NotFound => {}
            }
        }
        let looked = match (bare, self.options.component_path.is_empty()) {
            (Some(_), false) => format!(
                " (looked beside the profile and in the component path: {})",
                self.options
                    .component_path
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            (Some(_), true) => {
                "; a component of a workspace is found with --components DIR or OPROS_COMPONENT_PATH"
                    .to_string()
            }
            (None, _) => String::new(),
        };
        diags.error(
            &loc,
            el,
            format!("cannot find '{}': {err}{looked}", path.display()),
        );
        None
    }
}

/// The file's bytes, refusing what is not a regular file and reading at most
/// [`MAX_PROFILE_BYTES`] + 1 bytes, whatever the metadata says.
fn read_bounded(path: &Path) -> Result<Vec<u8>, String> {
    let not_regular = |m: &std::fs::Metadata| {
        let t = m.file_type();
        let what = if t.is_dir() {
            "a directory"
        } else {
            use std::os::unix::fs::FileTypeExt;
            if t.is_fifo() {
                "a FIFO"
            } else if t.is_char_device() || t.is_block_device() {
                "a device"
            } else if t.is_socket() {
                "a socket"
            } else {
                "not a regular file"
            }
        };
        format!("'{}' is {what}, not a profile", path.display())
    };
    // Refused before opening: opening a FIFO blocks until a writer comes.
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => return Err(not_regular(&m)),
        Ok(_) => {}
        Err(e) => return Err(format!("cannot read '{}': {e}", path.display())),
    }
    // Non-blocking, in case the file was replaced by a FIFO since.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| format!("cannot read '{}': {e}", path.display()))?;
    match file.metadata() {
        Ok(m) if !m.is_file() => return Err(not_regular(&m)),
        Ok(_) => {}
        Err(e) => return Err(format!("cannot read '{}': {e}", path.display())),
    }
    let mut bytes = Vec::new();
    file.take(MAX_PROFILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read '{}': {e}", path.display()))?;
    if bytes.len() as u64 > MAX_PROFILE_BYTES {
        return Err(format!(
            "'{}' is larger than {MAX_PROFILE_BYTES} bytes, the largest profile read",
            path.display()
        ));
    }
    Ok(bytes)
}

/// A file of `path`'s directory whose name differs from `path`'s only in case: the path to
/// read, its canonical form and the name found.
fn case_insensitive(path: &Path) -> Option<(PathBuf, PathBuf, String)> {
    let dir = path.parent()?;
    let name = path.file_name()?.to_str()?;
    let dir_for_read = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let found = std::fs::read_dir(dir_for_read)
        .ok()?
        .filter_map(Result::ok)
        .filter_map(|e| e.file_name().into_string().ok())
        .find(|n| n.eq_ignore_ascii_case(name))?;
    let actual = dir.join(&found);
    let c = std::fs::canonicalize(&actual).ok()?;
    Some((actual, c, found))
}

/// The file name of a reference that names a bare file (no directory part).
fn bare_file_name(reference: &str) -> Option<&str> {
    let r = reference.trim();
    (!r.is_empty() && !r.contains(['/', '\\']) && r != "." && r != "..").then_some(r)
}

enum Search {
    Found(PathBuf),
    /// Two component directories of one directory of the path hold the file.
    Ambiguous(PathBuf, Vec<PathBuf>),
    NotFound,
}

/// Looks for the bare file `name` in the directories of the search path (see the module docs).
fn search(dirs: &[PathBuf], name: &str) -> Search {
    let stem = Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    for d in dirs {
        for candidate in [
            d.join(name),
            d.join(&stem).join("profile").join(name),
            d.join(&stem).join(name),
        ] {
            if candidate.is_file() {
                return Search::Found(candidate);
            }
        }
        let Ok(entries) = std::fs::read_dir(d) else {
            continue;
        };
        let mut matches: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path().join("profile").join(name))
            .filter(|p| p.is_file())
            .collect();
        matches.sort();
        match matches.len() {
            0 => {}
            1 => return Search::Found(matches.remove(0)),
            _ => return Search::Ambiguous(d.clone(), matches),
        }
    }
    Search::NotFound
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
            if let Some(l) = self
                .loader
                .load_ref(&path, Some(r), Some((loc, "reference")), diags)
            {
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
        let l = self
            .loader
            .load_ref(&path, Some(reference), Some((at, "reference")), diags)?;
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
