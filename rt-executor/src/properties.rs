//! Component properties: named values from the profile (`properties/property@name@type`).

use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// One property.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Property {
    /// Its name.
    pub name: String,
    /// The type the profile names (`int`, `double`, `string`, ...), informative.
    pub type_name: String,
    /// The value as written.
    pub value: String,
}

/// The properties of a component instance.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Properties {
    items: Vec<Property>,
}

/// A property could not be read as the requested type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("property '{name}' = '{value}' is not a valid {wanted}")]
pub struct PropertyError {
    /// The property.
    pub name: String,
    /// Its value.
    pub value: String,
    /// The Rust type asked for.
    pub wanted: &'static str,
}

/// Whether `value` is a valid value of a property of the OPRoS type `type_name` (`int`,
/// `long`, `unsigned …`, `float`, `double`, `bool`; any other type, `string` included, takes
/// any text). Returns why not.
pub fn check_value(name: &str, type_name: &str, value: &str) -> Result<(), String> {
    let t = type_name.trim().to_ascii_lowercase();
    let v = value.trim();
    let ok = match t.as_str() {
        "int" | "long" | "short" | "long long" | "int32" | "int64" | "int16" | "char" => {
            v.parse::<i64>().is_ok()
        }
        "unsigned" | "unsigned int" | "unsigned long" | "unsigned short" | "unsigned char"
        | "uint32" | "uint64" | "uint16" => v.parse::<u64>().is_ok(),
        "float" | "double" => v.parse::<f64>().is_ok(),
        "bool" | "boolean" => matches!(v, "true" | "false" | "0" | "1"),
        _ => true,
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "'{value}' is not a valid {type_name} (the type of {name})"
        ))
    }
}

impl Properties {
    /// No properties.
    pub fn new() -> Self {
        Properties::default()
    }

    /// Adds or replaces a property.
    pub fn set(&mut self, name: &str, type_name: &str, value: &str) {
        match self.items.iter_mut().find(|p| p.name == name) {
            Some(p) => {
                p.type_name = type_name.to_string();
                p.value = value.to_string();
            }
            None => self.items.push(Property {
                name: name.to_string(),
                type_name: type_name.to_string(),
                value: value.to_string(),
            }),
        }
    }

    /// Builder form of [`Properties::set`] with an untyped value.
    pub fn with(mut self, name: &str, value: &str) -> Self {
        self.set(name, "string", value);
        self
    }

    /// The raw value.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.items
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.value.as_str())
    }

    /// The value parsed as `T`; `Ok(None)` if absent.
    pub fn parse<T: FromStr>(&self, name: &str) -> Result<Option<T>, PropertyError> {
        match self.get(name) {
            None => Ok(None),
            Some(v) => v.trim().parse::<T>().map(Some).map_err(|_| PropertyError {
                name: name.to_string(),
                value: v.to_string(),
                wanted: std::any::type_name::<T>(),
            }),
        }
    }

    /// The value parsed as `T`, or `default` if absent.
    pub fn parse_or<T: FromStr>(&self, name: &str, default: T) -> Result<T, PropertyError> {
        Ok(self.parse(name)?.unwrap_or(default))
    }

    /// Every property.
    pub fn iter(&self) -> impl Iterator<Item = &Property> {
        self.items.iter()
    }

    /// Number of properties.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}

impl FromIterator<Property> for Properties {
    fn from_iter<I: IntoIterator<Item = Property>>(iter: I) -> Self {
        let mut p = Properties::default();
        for item in iter {
            p.set(&item.name, &item.type_name, &item.value);
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_reads() {
        let p = Properties::new().with("rate", "2.5").with("name", "base");
        assert_eq!(p.parse::<f64>("rate").unwrap(), Some(2.5));
        assert_eq!(p.parse::<f64>("missing").unwrap(), None);
        assert_eq!(p.parse_or::<u32>("missing", 7).unwrap(), 7);
        let e = p.parse::<u32>("name").unwrap_err();
        assert_eq!(e.name, "name");
        assert!(e.to_string().contains("'base'"));
    }
}
