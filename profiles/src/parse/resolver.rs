//! What the readers need from the files around the one being read: the [`Resolver`] the loader
//! implements, the one that loads nothing, and a profile's default name.

use std::path::{Path, PathBuf};

use crate::diag::{Diags, Location};

/// What the readers need from the loader: other files.
pub(crate) trait Resolver {
    /// Resolves a reference relative to the directory of the file being read.
    fn resolve(&self, reference: &str) -> PathBuf;
    /// Loads the `data_type_list/reference` files of the component being read.
    fn data_type_refs(&mut self, refs: &[(String, Location)], diags: &mut Diags) -> Vec<PathBuf>;
    /// Whether `name` is a struct in scope (from the data type list, or found beside the file).
    fn is_struct(&mut self, name: &str, at: &Location, element: &str, diags: &mut Diags) -> bool;
    /// Loads a service port's `reference`; returns the path if it is a valid service profile.
    fn service_ref(
        &mut self,
        reference: &str,
        type_name: &str,
        at: &Location,
        diags: &mut Diags,
    ) -> Option<PathBuf>;
}

/// A resolver that loads nothing (parsing one file on its own).
pub(crate) struct NoFiles<'a> {
    pub dir: &'a Path,
}

impl Resolver for NoFiles<'_> {
    fn resolve(&self, reference: &str) -> PathBuf {
        resolve_reference(self.dir, reference)
    }
    fn data_type_refs(&mut self, refs: &[(String, Location)], _: &mut Diags) -> Vec<PathBuf> {
        refs.iter().map(|(r, _)| self.resolve(r)).collect()
    }
    fn is_struct(&mut self, _: &str, _: &Location, _: &str, _: &mut Diags) -> bool {
        false
    }
    fn service_ref(
        &mut self,
        reference: &str,
        _: &str,
        _: &Location,
        _: &mut Diags,
    ) -> Option<PathBuf> {
        Some(self.resolve(reference))
    }
}

/// `dir` joined with `reference`, with Windows separators (written by OPRoS's Windows tools)
/// turned into `/`.
pub(crate) fn resolve_reference(dir: &Path, reference: &str) -> PathBuf {
    let r = reference.trim().replace('\\', "/");
    let p = Path::new(&r);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

/// The name of a profile that has none: its file's stem.
pub(crate) fn file_stem(loc: &Location) -> String {
    loc.file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("unnamed")
        .to_string()
}
