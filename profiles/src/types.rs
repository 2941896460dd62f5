//! OPRoS C++ type names and the canonical payload type names the port layer compares.
//!
//! | OPRoS / C++                                         | canonical | kind      |
//! |-----------------------------------------------------|-----------|-----------|
//! | `bool`                                              | `bool`    | Primitive |
//! | `char`, `signed char`, `int8_t`                     | `i8`      | Primitive |
//! | `unsigned char`, `uint8_t`                          | `u8`      | Primitive |
//! | `short`, `short int`, `int16_t`                     | `i16`     | Primitive |
//! | `unsigned short`, `uint16_t`                        | `u16`     | Primitive |
//! | `int`, `signed`, `signed int`, `int32_t`            | `i32`     | Primitive |
//! | `unsigned`, `unsigned int`, `uint32_t`              | `u32`     | Primitive |
//! | `long`, `long int`, `long long`, `int64_t`          | `i64`     | Primitive |
//! | `unsigned long`, `unsigned long long`, `uint64_t`   | `u64`     | Primitive |
//! | `float`                                             | `f32`     | Primitive |
//! | `double`                                            | `f64`     | Primitive |
//! | `std::string`, `string`                             | `str`     | Str       |
//! | `std::vector<X>`, `vector<X>`                       | `[X']`    | Slice     |
//! | a struct of a `data_type` profile                   | its name  | Struct    |
//! | `void` (method return types only)                   | `()`      | Primitive |
//! | anything else                                       | verbatim  | Unmapped  |
//!
//! `long` is 64-bit as on LP64 Linux (OPRoS's Windows builds had a 32-bit `long`). The
//! `<cstdint>` names may carry a `std::` prefix. Whitespace is normalised before mapping
//! (`unsigned   int` and `std::vector< double >` are fine).

use std::fmt;

use serde::{Deserialize, Serialize};

/// What kind of payload a type name denotes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TypeKind {
    /// A fixed-size scalar (`i32`, `f64`, `bool`, ...).
    Primitive,
    /// A variable-length UTF-8 string, carried as a `str` slice port.
    Str,
    /// `std::vector<X>`: a slice port of `X`'s canonical type.
    Slice,
    /// A struct declared in a `data_type` profile; a Rust type of that name must be registered.
    Struct,
    /// A name this platform does not know; a Rust type of exactly that name must be registered.
    Unmapped,
}

/// A payload type as written in a profile and as the port layer compares it.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TypeName {
    /// As written in the profile (trimmed).
    pub original: String,
    /// The canonical name: `i32`, `str`, `[f64]`, a struct name, or the normalised original.
    pub canonical: String,
    /// Whether the port carries a variable-length slice (`str` and `[X]`).
    pub is_slice: bool,
    /// What it is.
    pub kind: TypeKind,
    /// For slices (`[X]`), the kind of `X` (Primitive, Struct or Unmapped).
    pub element: Option<TypeKind>,
}

impl TypeName {
    /// The name a Rust payload type must be registered under at deploy time, if any
    /// (a struct, an unmapped name, or the element of a slice of those).
    pub fn registered_type_needed(&self) -> Option<&str> {
        match (self.kind, self.element) {
            (TypeKind::Struct, _) => Some(&self.canonical),
            (TypeKind::Slice | TypeKind::Unmapped, Some(TypeKind::Struct | TypeKind::Unmapped)) => {
                Some(self.element_name())
            }
            (TypeKind::Unmapped, _) => Some(&self.canonical),
            _ => None,
        }
    }

    /// The canonical name of the element of a slice (`f64` for `[f64]`), or the canonical name.
    pub fn element_name(&self) -> &str {
        self.canonical
            .strip_prefix('[')
            .and_then(|s| s.strip_suffix(']'))
            .unwrap_or(&self.canonical)
    }
}

impl fmt::Display for TypeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.original == self.canonical {
            f.write_str(&self.canonical)
        } else {
            write!(f, "{} ({})", self.canonical, self.original)
        }
    }
}

/// Why a type name cannot be a port payload.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TypeMapError {
    /// The type name is empty.
    #[error("the type name is empty")]
    Empty,
    /// `std::vector<std::vector<X>>`.
    #[error(
        "'{0}' is a nested vector; a port carries one flat slice, so use std::vector<X> of a struct or flatten the data"
    )]
    NestedVector(String),
    /// `std::vector<std::string>`.
    #[error(
        "'{0}' is a vector of strings, which is not a flat payload; use one std::string port or a struct"
    )]
    VectorOfStrings(String),
    /// `void` where a value is needed.
    #[error("'void' is only allowed as a method return type")]
    Void,
}

/// The canonical name of a C++ primitive type, if it is one.
pub fn primitive(name: &str) -> Option<&'static str> {
    let n = name.strip_prefix("std::").unwrap_or(name);
    Some(match n {
        "bool" => "bool",
        "char" | "signed char" | "int8_t" => "i8",
        "unsigned char" | "uint8_t" => "u8",
        "short" | "short int" | "signed short" | "signed short int" | "int16_t" => "i16",
        "unsigned short" | "unsigned short int" | "uint16_t" => "u16",
        "int" | "signed" | "signed int" | "int32_t" => "i32",
        "unsigned" | "unsigned int" | "uint32_t" => "u32",
        "long" | "long int" | "signed long" | "long long" | "long long int"
        | "signed long long" | "int64_t" => "i64",
        "unsigned long"
        | "unsigned long int"
        | "unsigned long long"
        | "unsigned long long int"
        | "uint64_t" => "u64",
        "float" => "f32",
        "double" => "f64",
        _ => return None,
    })
}

/// Collapses runs of whitespace and removes whitespace around `<`, `>`, `,` and `::`.
pub fn normalize(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut pending_space = false;
    for c in name.trim().chars() {
        if c.is_whitespace() {
            pending_space = true;
            continue;
        }
        if pending_space {
            let prev = out.chars().last();
            let glue =
                matches!(c, '<' | '>' | ',' | ':') || matches!(prev, Some('<' | '>' | ',' | ':'));
            if !glue {
                out.push(' ');
            }
            pending_space = false;
        }
        out.push(c);
    }
    out
}

fn is_string(n: &str) -> bool {
    matches!(n, "std::string" | "string")
}

fn vector_element(n: &str) -> Option<&str> {
    n.strip_prefix("std::vector<")
        .or_else(|| n.strip_prefix("vector<"))
        .and_then(|s| s.strip_suffix('>'))
}

/// Maps an OPRoS type name to its canonical payload type.
///
/// `is_struct` says whether a name is a struct of a `data_type` profile in scope.
pub fn map_type(
    original: &str,
    is_struct: &mut dyn FnMut(&str) -> bool,
) -> Result<TypeName, TypeMapError> {
    let norm = normalize(original);
    if norm.is_empty() {
        return Err(TypeMapError::Empty);
    }
    let original = original.trim().to_string();
    if norm == "void" {
        return Err(TypeMapError::Void);
    }
    if let Some(p) = primitive(&norm) {
        return Ok(TypeName {
            original,
            canonical: p.to_string(),
            is_slice: false,
            kind: TypeKind::Primitive,
            element: None,
        });
    }
    if is_string(&norm) {
        return Ok(TypeName {
            original,
            canonical: "str".into(),
            is_slice: true,
            kind: TypeKind::Str,
            element: None,
        });
    }
    if let Some(inner) = vector_element(&norm) {
        if vector_element(inner).is_some() {
            return Err(TypeMapError::NestedVector(original));
        }
        if is_string(inner) {
            return Err(TypeMapError::VectorOfStrings(original));
        }
        if inner == "void" || inner.is_empty() {
            return Err(TypeMapError::Void);
        }
        let (elem, elem_kind) = if let Some(p) = primitive(inner) {
            (p.to_string(), TypeKind::Primitive)
        } else if is_struct(inner) {
            (inner.to_string(), TypeKind::Struct)
        } else {
            (inner.to_string(), TypeKind::Unmapped)
        };
        let kind = if elem_kind == TypeKind::Unmapped {
            TypeKind::Unmapped
        } else {
            TypeKind::Slice
        };
        return Ok(TypeName {
            original,
            canonical: format!("[{elem}]"),
            is_slice: true,
            kind,
            element: Some(elem_kind),
        });
    }
    let kind = if is_struct(&norm) {
        TypeKind::Struct
    } else {
        TypeKind::Unmapped
    };
    Ok(TypeName {
        original,
        canonical: norm,
        is_slice: false,
        kind,
        element: None,
    })
}

/// Maps a method return type: like [`map_type`], and `void` becomes `()`.
pub fn map_return_type(
    original: &str,
    is_struct: &mut dyn FnMut(&str) -> bool,
) -> Result<TypeName, TypeMapError> {
    if normalize(original) == "void" {
        return Ok(TypeName {
            original: original.trim().to_string(),
            canonical: "()".into(),
            is_slice: false,
            kind: TypeKind::Primitive,
            element: None,
        });
    }
    map_type(original, is_struct)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(s: &str) -> TypeName {
        map_type(s, &mut |n| n == "UserDataType").unwrap()
    }

    #[test]
    fn primitives_map() {
        for (cpp, rust) in [
            ("bool", "bool"),
            ("char", "i8"),
            ("unsigned char", "u8"),
            ("short", "i16"),
            ("unsigned short", "u16"),
            ("int", "i32"),
            ("unsigned int", "u32"),
            ("long", "i64"),
            ("long long", "i64"),
            ("int64_t", "i64"),
            ("unsigned long", "u64"),
            ("uint64_t", "u64"),
            ("int8_t", "i8"),
            ("uint8_t", "u8"),
            ("int16_t", "i16"),
            ("uint16_t", "u16"),
            ("int32_t", "i32"),
            ("std::uint32_t", "u32"),
            ("float", "f32"),
            ("double", "f64"),
            ("  unsigned \t int ", "u32"),
        ] {
            let t = m(cpp);
            assert_eq!(t.canonical, rust, "{cpp}");
            assert_eq!(t.kind, TypeKind::Primitive);
            assert!(!t.is_slice);
            assert_eq!(t.registered_type_needed(), None);
        }
    }

    #[test]
    fn strings_and_vectors_are_slices() {
        let s = m("std::string");
        assert_eq!(
            (s.canonical.as_str(), s.kind, s.is_slice),
            ("str", TypeKind::Str, true)
        );
        assert_eq!(m("string").canonical, "str");
        let v = m("std::vector< double >");
        assert_eq!(
            (v.canonical.as_str(), v.kind, v.is_slice),
            ("[f64]", TypeKind::Slice, true)
        );
        assert_eq!(v.element, Some(TypeKind::Primitive));
        assert_eq!(v.original, "std::vector< double >");
        assert_eq!(m("vector<unsigned char>").canonical, "[u8]");
        let vs = m("std::vector<UserDataType>");
        assert_eq!(
            (vs.canonical.as_str(), vs.kind),
            ("[UserDataType]", TypeKind::Slice)
        );
        assert_eq!(vs.registered_type_needed(), Some("UserDataType"));
    }

    #[test]
    fn nested_vectors_and_vectors_of_strings_are_rejected() {
        let e = map_type("std::vector<std::vector<double> >", &mut |_| false).unwrap_err();
        assert!(matches!(e, TypeMapError::NestedVector(_)));
        assert!(e.to_string().contains("nested vector"));
        let e = map_type("std::vector<std::string>", &mut |_| false).unwrap_err();
        assert!(matches!(e, TypeMapError::VectorOfStrings(_)));
        assert_eq!(map_type(" ", &mut |_| false), Err(TypeMapError::Empty));
        assert_eq!(map_type("void", &mut |_| false), Err(TypeMapError::Void));
    }

    #[test]
    fn structs_and_unmapped_names() {
        let s = m("UserDataType");
        assert_eq!(
            (s.canonical.as_str(), s.kind),
            ("UserDataType", TypeKind::Struct)
        );
        assert_eq!(s.registered_type_needed(), Some("UserDataType"));
        let u = m("cv::Mat");
        assert_eq!(
            (u.canonical.as_str(), u.kind),
            ("cv::Mat", TypeKind::Unmapped)
        );
        assert_eq!(u.registered_type_needed(), Some("cv::Mat"));
        let vu = m("std::vector<Pose>");
        assert_eq!(
            (vu.canonical.as_str(), vu.kind, vu.is_slice),
            ("[Pose]", TypeKind::Unmapped, true)
        );
        assert_eq!(vu.registered_type_needed(), Some("Pose"));
        assert_eq!(
            m("std::map<int,  double>").canonical,
            "std::map<int,double>"
        );
    }

    #[test]
    fn return_types_allow_void() {
        let v = map_return_type("void", &mut |_| false).unwrap();
        assert_eq!(v.canonical, "()");
        assert_eq!(
            map_return_type("int", &mut |_| false).unwrap().canonical,
            "i32"
        );
    }

    #[test]
    fn display_shows_both_names() {
        assert_eq!(m("std::string").to_string(), "str (std::string)");
        assert_eq!(m("UserDataType").to_string(), "UserDataType");
    }
}
