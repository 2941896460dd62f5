//! `service_port_type_profile` (methods and their parameters) and `data_type` (structs and
//! their items).

use super::fields::Fields;
use super::resolver::{Resolver, file_stem};
use crate::diag::{Diags, Location};
use crate::model::{
    CallType, DataTypeProfile, Method, Param, ServicePortTypeProfile, StructDef, StructItem,
};
use crate::types::{self, TypeKind, TypeName};
use crate::xml::Element;

/// Reads a `service_port_type_profile` (its first `service_port_type`).
pub(super) fn read_service_type(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> ServicePortTypeProfile {
    let mut f = Fields::new(root);
    let spts = f.children("service_port_type");
    f.finish(diags);
    let mut out = ServicePortTypeProfile {
        loc: root.loc.clone(),
        type_name: file_stem(&root.loc),
        methods: Vec::new(),
    };
    let Some(spt) = spts.first() else {
        diags.error(&root.loc, &root.name, "has no <service_port_type>");
        return out;
    };
    for extra in spts.iter().skip(1) {
        diags.warn(
            &extra.loc,
            "service_port_type",
            "only the first <service_port_type> of a profile is used",
        );
    }
    let mut sf = Fields::new(spt);
    if let Some(n) = sf.required("type_name", diags) {
        out.type_name = n.text;
    }
    // Every method name read, also of methods dropped for a bad type (a later one of the same
    // name is still a duplicate).
    let mut names: Vec<(String, Location)> = Vec::new();
    for m in sf.children("method") {
        if let Some(method) = read_method(m, &mut names, diags, resolver) {
            out.methods.push(method);
        }
    }
    sf.finish(diags);
    out
}

/// One `method`; `None` when it has no name, is a duplicate or has a bad return type.
fn read_method(
    m: &Element,
    names: &mut Vec<(String, Location)>,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<Method> {
    let mut mf = Fields::new(m);
    let name = mf.required("name", diags);
    let ret = mf.value("return_type", diags);
    let call = mf.value("call_type", diags);
    let params_el = mf.children("param");
    mf.finish(diags);
    let name = name?;
    if let Some((_, first)) = names.iter().find(|(n, _)| *n == name.text) {
        diags.error(
            &m.loc,
            "method",
            format!(
                "duplicate method '{}' (first at {}:{}); methods are called by name",
                name.text, first.line, first.column
            ),
        );
        return None;
    }
    names.push((name.text.clone(), m.loc.clone()));
    let return_type = match &ret {
        Some(v) => {
            let mut is_struct = |n: &str| resolver.is_struct(n, &v.loc, &v.element, diags);
            match types::map_return_type(&v.text, &mut is_struct) {
                Ok(t) => t,
                Err(e) => {
                    diags.error(&v.loc, &v.element, e.to_string());
                    return None;
                }
            }
        }
        None => {
            diags.warn(
                &m.loc,
                "method",
                format!("method '{}' has no return_type; void is assumed", name.text),
            );
            void_type()
        }
    };
    let call_type = match &call {
        None => CallType::Blocking,
        Some(v) => v
            .parse(
                diags,
                |t| match t.to_ascii_lowercase().as_str() {
                    "blocking" | "" => Some(CallType::Blocking),
                    "nonblocking" | "non-blocking" | "non_blocking" => Some(CallType::NonBlocking),
                    _ => None,
                },
                |t| format!("call_type '{t}' is not blocking or nonblocking"),
            )
            .unwrap_or(CallType::Blocking),
    };
    if call_type == CallType::NonBlocking && return_type.canonical != "()" {
        diags.warn(
            &m.loc,
            "method",
            format!(
                "nonblocking method '{}' returns {}; a nonblocking call returns no value",
                name.text, return_type.original
            ),
        );
    }
    Some(Method {
        loc: m.loc.clone(),
        name: name.text,
        return_type,
        call_type,
        params: read_params(&params_el, diags, resolver),
    })
}

/// The `param`s of a method, sorted by index (a missing index is the position, 1-based).
fn read_params(
    params_el: &[&Element],
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Vec<Param> {
    let mut params: Vec<(Param, Location)> = Vec::new();
    for (pos, pe) in params_el.iter().enumerate() {
        let mut pf = Fields::new(pe);
        let index_v = pf.value("index", diags);
        let type_v = pf.required("type", diags);
        let pname = pf.value("name", diags).map(|v| v.text).unwrap_or_default();
        pf.ignore("default");
        pf.finish(diags);
        let index = match &index_v {
            Some(v) => {
                let Some(i) = v.parse(
                    diags,
                    |t| t.parse::<u32>().ok(),
                    |t| format!("param index '{t}' is not a number"),
                ) else {
                    continue;
                };
                i
            }
            None => u32::try_from(pos + 1).unwrap_or(u32::MAX),
        };
        let Some(type_v) = type_v else { continue };
        let mut is_struct = |n: &str| resolver.is_struct(n, &type_v.loc, &type_v.element, diags);
        let type_name = match types::map_type(&type_v.text, &mut is_struct) {
            Ok(t) => t,
            Err(e) => {
                diags.error(&type_v.loc, &type_v.element, e.to_string());
                continue;
            }
        };
        if let Some((_, l0)) = params.iter().find(|(p, _)| p.index == index) {
            diags.error(
                &pe.loc,
                "param",
                format!(
                    "duplicate param index {index} (first at {}:{})",
                    l0.line, l0.column
                ),
            );
            continue;
        }
        params.push((
            Param {
                index,
                type_name,
                name: pname,
            },
            pe.loc.clone(),
        ));
    }
    params.sort_by_key(|(p, _)| p.index);
    params.into_iter().map(|(p, _)| p).collect()
}

/// The return type of a method without `return_type`.
fn void_type() -> TypeName {
    TypeName {
        original: "void".into(),
        canonical: "()".into(),
        is_slice: false,
        kind: TypeKind::Primitive,
        element: None,
    }
}

/// Reads a `data_type` profile.
pub(super) fn read_data_type(
    root: &Element,
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> DataTypeProfile {
    let mut f = Fields::new(root);
    let structs_el = f.children("struct");
    f.finish(diags);
    // Names of this file's structs are in scope for its items.
    let local: Vec<String> = structs_el
        .iter()
        .filter_map(|s| s.attrs.iter().find(|a| a.name == "name"))
        .map(|a| a.value.trim().to_string())
        .collect();
    let mut structs: Vec<StructDef> = Vec::new();
    for s in structs_el {
        if let Some(def) = read_struct(s, &structs, &local, diags, resolver) {
            structs.push(def);
        }
    }
    if structs.is_empty() {
        diags.warn(&root.loc, &root.name, "declares no <struct>");
    }
    DataTypeProfile {
        loc: root.loc.clone(),
        structs,
    }
}

/// One `struct`; `None` when it has no name or is a duplicate.
fn read_struct(
    s: &Element,
    earlier: &[StructDef],
    local: &[String],
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<StructDef> {
    let mut sf = Fields::new(s);
    let Some(name) = sf.required("name", diags) else {
        sf.finish(diags);
        return None;
    };
    if let Some(prev) = earlier.iter().find(|p| p.name == name.text) {
        diags.error(
            &s.loc,
            "struct",
            format!(
                "duplicate struct '{}' (first at {}:{})",
                name.text, prev.loc.line, prev.loc.column
            ),
        );
        sf.finish(diags);
        return None;
    }
    let mut items: Vec<StructItem> = Vec::new();
    for it in sf.children("item") {
        if let Some(item) = read_item(it, &name.text, &items, local, diags, resolver) {
            items.push(item);
        }
    }
    sf.finish(diags);
    if items.is_empty() {
        diags.warn(
            &s.loc,
            "struct",
            format!("struct '{}' has no items", name.text),
        );
    }
    Some(StructDef {
        loc: s.loc.clone(),
        name: name.text,
        items,
    })
}

/// One `item@type` of struct `owner` (its name is its text, or a `name` attribute).
fn read_item(
    it: &Element,
    owner: &str,
    earlier: &[StructItem],
    local: &[String],
    diags: &mut Diags,
    resolver: &mut dyn Resolver,
) -> Option<StructItem> {
    let mut itf = Fields::new(it);
    let type_v = itf.required("type", diags);
    let default = itf.value("default", diags).map(|v| v.text);
    let iname = match itf.attr("name") {
        Some(a) => a.value.trim().to_string(),
        None => it.trimmed_text().to_string(),
    };
    itf.finish_text(diags);
    let type_v = type_v?;
    if iname.is_empty() {
        diags.error(
            &it.loc,
            "item",
            "has no name (write it as the element's text)",
        );
        return None;
    }
    if let Some(prev) = earlier.iter().find(|p| p.name == iname) {
        diags.error(
            &it.loc,
            "item",
            format!(
                "duplicate item '{iname}' in struct '{owner}' (first at {}:{})",
                prev.loc.line, prev.loc.column
            ),
        );
        return None;
    }
    let mut is_struct =
        |n: &str| local.iter().any(|l| l == n) || resolver.is_struct(n, &type_v.loc, "item", diags);
    let type_name = match types::map_type(&type_v.text, &mut is_struct) {
        Ok(t) => t,
        Err(e) => {
            diags.error(&type_v.loc, "item", e.to_string());
            return None;
        }
    };
    if type_name.canonical == owner {
        diags.error(
            &it.loc,
            "item",
            format!("struct '{owner}' cannot contain itself"),
        );
        return None;
    }
    if type_name.kind == TypeKind::Unmapped {
        diags.warn(
            &type_v.loc,
            "item",
            format!(
                "item '{iname}': type '{}' is neither a mapped C++ type nor a known struct; a Rust type of that name must exist",
                type_name.original
            ),
        );
    }
    Some(StructItem {
        loc: it.loc.clone(),
        name: iname,
        type_name,
        default,
    })
}

#[cfg(test)]
mod tests {
    use super::super::read_for_test as read;
    use crate::model::{CallType, Profile};
    use crate::types::TypeKind;

    #[test]
    fn service_type_profile() {
        let (p, d) = read(
            "<?xml version=\"1.0\"?><service_port_type_profile><service_port_type><type_name>Nav</type_name>\
             <method name=\"go\" return_type=\"bool\" call_type=\"blocking\">\
               <param index=\"2\"><type>double</type><name>y</name></param>\
               <param index=\"1\"><type>double</type><name>x</name></param></method>\
             <method name=\"stop\" return_type=\"int\" call_type=\"nonblocking\"/>\
             </service_port_type></service_port_type_profile>",
        );
        let Some(Profile::ServicePortType(s)) = p else {
            panic!()
        };
        assert_eq!(s.type_name, "Nav");
        assert_eq!(s.methods[0].params[0].name, "x");
        assert_eq!(s.methods[0].return_type.canonical, "bool");
        assert_eq!(s.methods[1].call_type, CallType::NonBlocking);
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].message.contains("nonblocking call returns no value"));
    }

    #[test]
    fn data_type_profile() {
        let (p, d) = read(
            "<?xml version=\"1.0\"?><data_type><struct name=\"Pose\"><item type=\"double\">x</item><item type=\"double\">y</item></struct>\
             <struct name=\"Path\"><item type=\"std::vector&lt;Pose&gt;\">poses</item><item type=\"Path\">next</item></struct></data_type>",
        );
        let Some(Profile::DataType(t)) = p else {
            panic!()
        };
        assert_eq!(t.structs.len(), 2);
        assert_eq!(t.structs[1].items[0].type_name.canonical, "[Pose]");
        assert_eq!(t.structs[1].items[0].type_name.kind, TypeKind::Slice);
        assert!(
            d.iter()
                .any(|x| x.is_error() && x.message.contains("cannot contain itself"))
        );
    }
}
