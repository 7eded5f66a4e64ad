//! `include/balance_client.h`, the wire protocol for C and C++ drivers and monitors, is
//! rendered here from this crate's sources, and the checked-in file must be exactly that
//! rendering: CI's `cargo test` fails on a header that no longer matches the Rust types.
//! Regenerate it with `BLESS=1 cargo test -p balance-client --test c_header`.
//!
//! cbindgen renders the `#[repr(C)]` messages with their documentation and constants. It
//! reads a copy of the sources that says in plain Rust what it cannot work out itself:
//! - the wire codes (`Mode`, `FaultCode`, ...) are declared through `wire_code_enum!`, whose
//!   body is an ordinary enum: the copy has that enum, `#[repr(u32)]`, after a check that its
//!   variants and codes are the compiled enum's;
//! - an array length that is an associated constant (`[u64; RejectReason::COUNT]`) becomes
//!   a free constant (`RejectReason_COUNT`, the C name it would have had): cbindgen writes
//!   associated constants after their struct, too late for a C array length;
//! - the integer literals of `u32` and `u64` constants carry the suffix, so that
//!   `1 << 31` stays unsigned in C;
//! - constants a C macro cannot hold (struct values, arrays of strings) are left out.
//!
//! The rest is written here from the same sources or from compiled values: `&str` constants
//! (the parts of the service names) as string macros, the iceoryx2 type names
//! (`wire_layout`), the QoS of every service (`qos`), the real-time status bits
//! (`rt::STEPS`), and the sizes and alignments the header asserts at compile time.
//!
//! Every C name starts with `balanced_`, because C has one namespace and the vendor SDK a
//! driver includes beside this header may have its own `Setpoint` or `Telemetry`.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use balance_client::wire_layout::{self, TypeLayout};
use balance_client::{
    qos, rt, Counters, EventQos, FaultCode, Mode, OperatorAnswer, OperatorAsk, PubSubQos,
    RejectReason, Request, RequestResponseQos, RequestVerdict, Stage, TrajectoryKind,
    TransitionCause,
};

const PREFIX: &str = "balanced_";
const GUARD: &str = "BALANCE_CLIENT_H";
const BLESS_COMMAND: &str = "BLESS=1 cargo test -p balance-client --test c_header";

/// Constants declared in an inline module, renamed to say what they belong to.
const MODULE_CONSTANT_PREFIXES: [(&str, &str); 1] = [("flags", "CycleRecord_FLAG_")];

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn header_path() -> PathBuf {
    crate_dir().join("include/balance_client.h")
}

/// The wire messages (every file of `src/messages`, so a new one cannot be left out) and the
/// service names, relative to `src/`, parsed.
fn wire_sources() -> Vec<(PathBuf, syn::File)> {
    let src = crate_dir().join("src");
    let mut files: Vec<PathBuf> = std::fs::read_dir(src.join("messages"))
        .unwrap_or_else(|e| panic!("{}/messages: {e}", src.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .map(|p| p.strip_prefix(&src).unwrap().to_owned())
        .collect();
    files.sort();
    files.push("names.rs".into());
    files
        .into_iter()
        .map(|rel| {
            let file = parse(&src.join(&rel));
            (rel, file)
        })
        .collect()
}

fn parse(path: &Path) -> syn::File {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `///` lines of an item, without the one leading space rustdoc strips too.
fn docs(attrs: &[syn::Attribute]) -> Vec<String> {
    attrs
        .iter()
        .filter(|a| a.path().is_ident("doc"))
        .filter_map(|a| match &a.meta {
            syn::Meta::NameValue(syn::MetaNameValue {
                value:
                    syn::Expr::Lit(syn::ExprLit {
                        lit: syn::Lit::Str(s),
                        ..
                    }),
                ..
            }) => Some(s.value()),
            _ => None,
        })
        .map(|line| line.strip_prefix(' ').unwrap_or(&line).to_owned())
        .collect()
}

/// A `/** ... */` block in cbindgen's C style, so the added parts read like the rest.
fn doc_block(lines: &[String]) -> String {
    let mut out = String::from("/**\n");
    for line in lines {
        if line.is_empty() {
            out.push_str(" *\n");
        } else {
            writeln!(out, " * {line}").unwrap();
        }
    }
    out.push_str(" */\n");
    out
}

/// Rustdoc links (`` [`Mode`](super::Mode) ``, `` [`flags`] ``) as the plain code spans a C
/// reader can follow: the path after them means nothing outside Rust.
fn plain_links(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("[`") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 1..];
        let Some(end) = after.find("`]") else {
            out.push_str(&rest[start..]);
            return out;
        };
        out.push_str(&after[..end + 1]);
        rest = &after[end + 2..];
        if rest.starts_with('(') {
            if let Some(close) = rest.find(')') {
                rest = &rest[close + 1..];
            }
        }
    }
    out.push_str(rest);
    out
}

// ---- the copy of the sources cbindgen reads ----

/// Every variant's Debug name and wire code, from the compiled enum.
fn codes_of<T: core::fmt::Debug + Copy + Into<u32>>(all: &[T]) -> Vec<(String, u32)> {
    all.iter().map(|&v| (format!("{v:?}"), v.into())).collect()
}

/// The compiled enum behind each `wire_code_enum!`, so the parsed declaration is checked
/// against what the daemon actually decodes.
fn compiled_codes(name: &str) -> Option<Vec<(String, u32)>> {
    Some(match name {
        "Mode" => codes_of(Mode::ALL),
        "FaultCode" => codes_of(FaultCode::ALL),
        "Request" => codes_of(Request::ALL),
        "TrajectoryKind" => codes_of(TrajectoryKind::ALL),
        "RejectReason" => codes_of(RejectReason::ALL),
        "TransitionCause" => codes_of(TransitionCause::ALL),
        "RequestVerdict" => codes_of(RequestVerdict::ALL),
        "OperatorAsk" => codes_of(OperatorAsk::ALL),
        "OperatorAnswer" => codes_of(OperatorAnswer::ALL),
        _ => return None,
    })
}

/// The body of a `wire_code_enum!` as a `#[repr(u32)]` enum with its docs.
fn code_enum(mac: &syn::Macro) -> syn::ItemEnum {
    let mut e: syn::ItemEnum = syn::parse2(mac.tokens.clone())
        .unwrap_or_else(|err| panic!("a wire_code_enum! body is not an enum: {err}"));
    let name = e.ident.to_string();
    let parsed: Vec<(String, u32)> = e
        .variants
        .iter()
        .map(|v| {
            let code = match &v.discriminant {
                Some((
                    _,
                    syn::Expr::Lit(syn::ExprLit {
                        lit: syn::Lit::Int(i),
                        ..
                    }),
                )) => i.base10_parse().unwrap(),
                _ => panic!("{name}::{} has no literal code", v.ident),
            };
            (v.ident.to_string(), code)
        })
        .collect();
    let compiled = compiled_codes(&name).unwrap_or_else(|| {
        panic!("{name} is a new wire_code_enum: add it to compiled_codes in this file")
    });
    assert_eq!(
        parsed, compiled,
        "{name}: the source and the compiled enum differ"
    );
    e.attrs.retain(|a| a.path().is_ident("doc"));
    e.attrs.push(syn::parse_quote!(#[repr(u32)]));
    e
}

/// The body of `counters!`, a plain struct, after a check that its fields are the compiled
/// `Counters::FIELDS`.
fn counters_struct(mac: &syn::Macro) -> syn::ItemStruct {
    let s: syn::ItemStruct = syn::parse2(mac.tokens.clone())
        .unwrap_or_else(|err| panic!("the counters! body is not a struct: {err}"));
    let parsed: Vec<String> = s
        .fields
        .iter()
        .map(|f| f.ident.as_ref().unwrap().to_string())
        .collect();
    let compiled: Vec<&str> = Counters::FIELDS.iter().map(|f| f.name).collect();
    assert_eq!(
        parsed, compiled,
        "counters!: the source and the compiled table differ"
    );
    s
}

fn type_ident(ty: &syn::Type) -> Option<String> {
    match ty {
        syn::Type::Path(p) => p.path.get_ident().map(|i| i.to_string()),
        _ => None,
    }
}

/// Whether a constant of this type can be a C macro: integers, floats and bools.
fn is_primitive(ty: &syn::Type) -> bool {
    const PRIMITIVES: [&str; 13] = [
        "u8", "u16", "u32", "u64", "usize", "i8", "i16", "i32", "i64", "isize", "f32", "f64",
        "bool",
    ];
    type_ident(ty).is_some_and(|t| PRIMITIVES.contains(&t.as_str()))
}

/// Suffixes the unsuffixed integer literals of a `u32` or `u64` constant's value.
fn suffix_literals(ty: &syn::Type, expr: &mut syn::Expr) {
    fn visit(expr: &mut syn::Expr, suffix: &str) {
        match expr {
            syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Int(i),
                ..
            }) if i.suffix().is_empty() => {
                *i = syn::LitInt::new(&format!("{}{suffix}", i.base10_digits()), i.span());
            }
            syn::Expr::Binary(b) => {
                visit(&mut b.left, suffix);
                // A shift count is not a value of the constant's type.
                if !matches!(b.op, syn::BinOp::Shl(_) | syn::BinOp::Shr(_)) {
                    visit(&mut b.right, suffix);
                }
            }
            syn::Expr::Paren(p) => visit(&mut p.expr, suffix),
            syn::Expr::Unary(u) => visit(&mut u.expr, suffix),
            _ => {}
        }
    }
    if let Some(suffix) = type_ident(ty).filter(|t| t == "u32" || t == "u64") {
        visit(expr, &suffix);
    }
}

/// `array`'s length as `(owner, name)` where it is an associated constant `Owner::NAME`
/// (`Self::NAME` in a struct named `owner_of_self`).
fn associated_length(array: &syn::TypeArray, owner_of_self: &str) -> Option<(String, String)> {
    let syn::Expr::Path(p) = &array.len else {
        return None;
    };
    let segments: Vec<String> = p
        .path
        .segments
        .iter()
        .map(|s| s.ident.to_string())
        .collect();
    let [owner, name] = segments.as_slice() else {
        return None;
    };
    let owner = if owner == "Self" {
        owner_of_self
    } else {
        owner
    };
    Some((owner.to_owned(), name.clone()))
}

/// The associated constants used as array lengths in the structs, as `(owner, name)`.
fn array_lengths(files: &[(PathBuf, syn::File)]) -> BTreeSet<(String, String)> {
    fn visit(ty: &syn::Type, owner_of_self: &str, found: &mut BTreeSet<(String, String)>) {
        let syn::Type::Array(array) = ty else { return };
        found.extend(associated_length(array, owner_of_self));
        visit(&array.elem, owner_of_self, found);
    }
    let mut found = BTreeSet::new();
    for (_, file) in files {
        for item in &file.items {
            if let syn::Item::Struct(s) = item {
                for field in &s.fields {
                    visit(&field.ty, &s.ident.to_string(), &mut found);
                }
            }
        }
    }
    found
}

/// `[T; Owner::NAME]` → `[T; Owner_NAME]`, the free constant [`lengths_hoisted`] makes.
fn rename_array_lengths(ty: &mut syn::Type, owner_of_self: &str) {
    let syn::Type::Array(array) = ty else { return };
    if let Some((owner, name)) = associated_length(array, owner_of_self) {
        array.len = syn::parse_str(&format!("{owner}_{name}")).unwrap();
    }
    rename_array_lengths(&mut array.elem, owner_of_self);
}

/// One source file as cbindgen should read it (see the module documentation).
fn for_cbindgen(file: &syn::File, lengths: &BTreeSet<(String, String)>) -> syn::File {
    let mut items = Vec::new();
    for item in &file.items {
        match item {
            syn::Item::Macro(m) if m.mac.path.is_ident("wire_code_enum") => {
                items.push(syn::Item::Enum(code_enum(&m.mac)));
            }
            syn::Item::Macro(m) if m.mac.path.is_ident("counters") => {
                items.push(syn::Item::Struct(counters_struct(&m.mac)));
            }
            syn::Item::Struct(s) => {
                let mut s = s.clone();
                let owner = s.ident.to_string();
                for field in s.fields.iter_mut() {
                    rename_array_lengths(&mut field.ty, &owner);
                }
                items.push(syn::Item::Struct(s));
            }
            syn::Item::Impl(imp) if imp.trait_.is_none() => {
                let mut imp = imp.clone();
                let owner = type_ident(&imp.self_ty).unwrap_or_default();
                let mut hoisted = Vec::new();
                imp.items.retain_mut(|impl_item| {
                    let syn::ImplItem::Const(c) = impl_item else {
                        return true;
                    };
                    if !is_primitive(&c.ty) {
                        return false;
                    }
                    suffix_literals(&c.ty, &mut c.expr);
                    if lengths.contains(&(owner.clone(), c.ident.to_string())) {
                        let free = syn::Ident::new(&format!("{owner}_{}", c.ident), c.ident.span());
                        let (attrs, ty, expr) = (&c.attrs, &c.ty, &c.expr);
                        hoisted.push(syn::parse_quote!(#(#attrs)* pub const #free: #ty = #expr;));
                        return false;
                    }
                    true
                });
                items.push(syn::Item::Impl(imp));
                items.extend(hoisted);
            }
            syn::Item::Const(c) => {
                let mut c = c.clone();
                suffix_literals(&c.ty, &mut c.expr);
                items.push(syn::Item::Const(c));
            }
            syn::Item::Mod(m) => {
                let mut m = m.clone();
                if let Some((_, inner)) = &mut m.content {
                    for item in inner.iter_mut() {
                        if let syn::Item::Const(c) = item {
                            suffix_literals(&c.ty, &mut c.expr);
                        }
                    }
                }
                items.push(syn::Item::Mod(m));
            }
            other => items.push(other.clone()),
        }
    }
    syn::File {
        shebang: None,
        attrs: file.attrs.clone(),
        items,
    }
}

/// Constants of inline modules (`messages::trace::flags::REJECTED`) reach cbindgen by their
/// bare name; give them the name of what they belong to (`CycleRecord_FLAG_REJECTED`).
fn module_constant_renames(files: &[(PathBuf, syn::File)]) -> BTreeMap<String, String> {
    let mut renames = BTreeMap::new();
    for item in files.iter().flat_map(|(_, f)| &f.items) {
        let syn::Item::Mod(m) = item else { continue };
        let Some((_, items)) = &m.content else {
            continue;
        };
        let module = m.ident.to_string();
        for item in items {
            if let syn::Item::Const(c) = item {
                let (_, prefix) = MODULE_CONSTANT_PREFIXES
                    .iter()
                    .find(|(m, _)| *m == module)
                    .unwrap_or_else(|| {
                        panic!(
                            "constants of module {module}: name them in MODULE_CONSTANT_PREFIXES"
                        )
                    });
                renames.insert(c.ident.to_string(), format!("{prefix}{}", c.ident));
            }
        }
    }
    renames
}

// ---- what cbindgen cannot render ----

/// A C string literal; names and type names are plain ASCII, so nothing needs escaping.
fn c_string(value: &str) -> String {
    assert!(
        value
            .bytes()
            .all(|b| b.is_ascii_graphic() && b != b'"' && b != b'\\'),
        "{value:?} would need escaping in C"
    );
    format!("\"{value}\"")
}

/// Every top-level `pub const NAME: &str` as a string macro with its docs.
fn string_constants(files: &[(PathBuf, syn::File)]) -> String {
    let mut out = String::new();
    for item in files.iter().flat_map(|(_, f)| &f.items) {
        let syn::Item::Const(c) = item else { continue };
        let syn::Type::Reference(r) = &*c.ty else {
            continue;
        };
        if !matches!(&*r.elem, syn::Type::Path(p) if p.path.is_ident("str")) {
            continue;
        }
        let syn::Expr::Lit(syn::ExprLit {
            lit: syn::Lit::Str(value),
            ..
        }) = &*c.expr
        else {
            panic!("{}: only a literal &str can become a C string", c.ident);
        };
        out.push_str(&doc_block(&docs(&c.attrs)));
        writeln!(
            out,
            "#define {PREFIX}{} {}",
            c.ident,
            c_string(&value.value())
        )
        .unwrap();
        out.push('\n');
    }
    out
}

fn type_names(layouts: &[TypeLayout]) -> String {
    let mut out = doc_block(&[
        "The iceoryx2 type name of each message. iceoryx2 compares it, with the size and the"
            .into(),
        "alignment, when a service is opened: open every service with the name of its payload"
            .into(),
        "(C: `iox2_service_builder_pub_sub_set_payload_type_details`; C++: the".into(),
        "`IOX2_TYPE_NAME` of the `balanced::` types below), or the daemon's peers refuse it."
            .into(),
    ]);
    for t in layouts {
        writeln!(
            out,
            "#define {PREFIX}{}_TYPE_NAME {}",
            t.name,
            c_string(t.type_name)
        )
        .unwrap();
    }
    out.push('\n');
    out
}

/// A QoS field's value as C reads it.
trait CValue {
    fn c_value(self) -> String;
}
impl CValue for usize {
    fn c_value(self) -> String {
        self.to_string()
    }
}
impl CValue for bool {
    fn c_value(self) -> String {
        u8::from(self).to_string()
    }
}

/// The fields of a QoS struct with their values; exhaustive, so a new field fails to compile.
macro_rules! qos_fields {
    ($value:expr, $ty:ident { $($field:ident),+ $(,)? }) => {{
        let $ty { $($field),+ } = $value;
        vec![$((stringify!($field).to_uppercase(), $field.c_value())),+]
    }};
}

fn compiled_qos(name: &str) -> Option<Vec<(String, String)>> {
    let pubsub = |q: PubSubQos| {
        qos_fields!(
            q,
            PubSubQos {
                max_publishers,
                max_subscribers,
                subscriber_max_buffer_size,
                history_size,
                enable_safe_overflow,
                max_nodes,
            }
        )
    };
    let event = |q: EventQos| {
        qos_fields!(
            q,
            EventQos {
                max_notifiers,
                max_listeners,
                max_nodes,
            }
        )
    };
    let request_response = |q: RequestResponseQos| {
        qos_fields!(
            q,
            RequestResponseQos {
                max_clients,
                max_servers,
                max_active_requests_per_client,
                max_response_buffer_size,
                max_nodes,
            }
        )
    };
    Some(match name {
        "STATE" => pubsub(qos::STATE),
        "COMMAND" => pubsub(qos::COMMAND),
        "TELEMETRY" => pubsub(qos::TELEMETRY),
        "TRACE" => pubsub(qos::TRACE),
        "EVENT" => event(qos::EVENT),
        "OPERATOR" => request_response(qos::OPERATOR),
        "OPERATOR_EVENT" => event(qos::OPERATOR_EVENT),
        _ => return None,
    })
}

/// Every QoS constant of `qos.rs` (those whose type is a `…Qos` struct), found in the source
/// (so none is left out), with its docs and its compiled value.
fn qos_constants() -> String {
    let qos_file = parse(&crate_dir().join("src/qos.rs"));
    let module: Vec<_> = qos_file
        .items
        .iter()
        .filter(|item| match item {
            syn::Item::Const(c) => matches!(&*c.ty, syn::Type::Path(p)
                if p.path.segments.last().is_some_and(|s| s.ident.to_string().ends_with("Qos"))),
            _ => false,
        })
        .collect();
    assert!(!module.is_empty(), "src/qos.rs has no QoS constant");
    let mut out = doc_block(&[
        "The QoS of every service. iceoryx2 fixes them when the first peer creates a service"
            .into(),
        "and refuses a peer that asks for other values, so pass exactly these to the service"
            .into(),
        "builder (`max_publishers`, ..., `enable_safe_overflow`, `max_nodes`).".into(),
    ]);
    out.push('\n');
    for item in module {
        let syn::Item::Const(c) = item else { continue };
        let name = c.ident.to_string();
        let fields = compiled_qos(&name)
            .unwrap_or_else(|| panic!("qos::{name} is new: add it to compiled_qos in this file"));
        out.push_str(&doc_block(&docs(&c.attrs)));
        for (field, value) in fields {
            writeln!(out, "#define {PREFIX}QOS_{name}_{field} {value}").unwrap();
        }
        out.push('\n');
    }
    out
}

fn rt_status_bits() -> String {
    let mut out = String::new();
    for spec in &rt::STEPS {
        let bit = spec.status_bit;
        assert!(bit.is_power_of_two(), "{}: not one bit", spec.name);
        out.push_str(&doc_block(&[format!(
            "Bit of `balanced_Telemetry::rt_status`: the daemon's `{}` step succeeded.",
            spec.name
        )]));
        writeln!(
            out,
            "#define {PREFIX}RT_STATUS_{} (1u << {})",
            spec.name.to_uppercase(),
            bit.trailing_zeros()
        )
        .unwrap();
    }
    out.push('\n');
    out
}

/// The rows of `latency_ns`, one macro per stage named by its one name.
fn stage_indices() -> String {
    let mut out = String::new();
    for stage in Stage::ALL {
        out.push_str(&doc_block(&[format!(
            "Row of `balanced_Telemetry::latency_ns`: the `{}` stage.",
            stage.name()
        )]));
        writeln!(
            out,
            "#define {PREFIX}Telemetry_STAGE_{} {}",
            stage.name().to_uppercase(),
            stage.index()
        )
        .unwrap();
    }
    out.push('\n');
    out
}

/// Compile-time checks of the sizes and alignments, and the C++ payload types.
fn trailer(layouts: &[TypeLayout]) -> String {
    let mut out = doc_block(&[
        "The compiler including this header must lay the structs out as Rust does. A packing"
            .into(),
        "pragma or flag in force before the #include would silently shift fields; these fail"
            .into(),
        "the build instead (sizes of the 64-bit Linux targets the daemon runs on).".into(),
    ]);
    out.push_str(
        "#if defined(__cplusplus)\n\
         #define balanced_LAYOUT_CHECK(type, size, align) \\\n  \
         static_assert(sizeof(type) == (size) && alignof(type) == (align), \\\n                \
         #type \" is not laid out as the Rust wire type\")\n\
         #else\n\
         #define balanced_LAYOUT_CHECK(type, size, align) \\\n  \
         _Static_assert(sizeof(type) == (size) && _Alignof(type) == (align), \\\n                 \
         #type \" is not laid out as the Rust wire type\")\n\
         #endif\n",
    );
    for t in layouts {
        writeln!(
            out,
            "balanced_LAYOUT_CHECK({PREFIX}{}, {}, {});",
            t.name, t.size, t.align
        )
        .unwrap();
    }
    out.push_str("#undef balanced_LAYOUT_CHECK\n\n#if defined(__cplusplus)\n");
    out.push_str(&doc_block(&[
        "The messages as C++ payload types: each is its C struct (same size, alignment and".into(),
        "fields) with the `IOX2_TYPE_NAME` iceoryx2's C++ bindings look up, so".into(),
        "`publish_subscribe<balanced::StateSample>()` opens the daemon's service.".into(),
    ]));
    out.push_str("namespace balanced {\n");
    for t in layouts {
        writeln!(
            out,
            "struct {name} : ::{PREFIX}{name} {{\n  \
             static constexpr const char *IOX2_TYPE_NAME = {PREFIX}{name}_TYPE_NAME;\n\
             }};\n\
             static_assert(sizeof({name}) == sizeof(::{PREFIX}{name}) && \
             alignof({name}) == alignof(::{PREFIX}{name}), \"{name} adds nothing to the wire\");",
            name = t.name
        )
        .unwrap();
    }
    out.push_str("}  // namespace balanced\n#endif\n\n");
    writeln!(out, "#endif  /* {GUARD} */").unwrap();
    out
}

fn render_header() -> String {
    let sources = wire_sources();
    let copy_dir = copy_for_cbindgen(&sources);
    let layouts = wire_layout::all();
    let config = cbindgen_config(&sources, &layouts);
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(copy_dir.join("messages/mod.rs"))
        .with_src(copy_dir.join("names.rs"))
        .generate()
        .expect("cbindgen could not render the header")
        .write(&mut out);
    plain_links(&String::from_utf8(out).unwrap())
}

/// Writes the wire sources, rewritten for cbindgen, under the test's temporary directory;
/// returns that directory.
fn copy_for_cbindgen(sources: &[(PathBuf, syn::File)]) -> PathBuf {
    let lengths = array_lengths(sources);
    let copy_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_header_src");
    for (rel, file) in sources {
        let path = copy_dir.join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let copy = for_cbindgen(file, &lengths);
        std::fs::write(&path, quote::quote!(#copy).to_string()).unwrap();
    }
    copy_dir
}

/// The names of the enums `wire_code_enum!` declares, which cbindgen must export.
fn code_enum_names(sources: &[(PathBuf, syn::File)]) -> Vec<String> {
    sources
        .iter()
        .flat_map(|(_, f)| &f.items)
        .filter_map(|item| match item {
            syn::Item::Macro(m) if m.mac.path.is_ident("wire_code_enum") => {
                Some(code_enum(&m.mac).ident.to_string())
            }
            _ => None,
        })
        .collect()
}

fn header_comment() -> String {
    format!(
        "/*\n \
         * balance_client.h: the wire protocol of the balanced daemon for C and C++ drivers\n \
         * and monitors: the messages, their flags and codes, the iceoryx2 type names, the\n \
         * service names and their QoS.\n \
         *\n \
         * Generated from client-lib's Rust sources by client-lib/tests/c_header.rs; do not\n \
         * edit. Regenerate with `{BLESS_COMMAND}`.\n \
         *\n \
         * Codes (mode, fault, request...) travel as uint32_t, never as C enums: another\n \
         * process can write any value, so compare against the enumerators and treat an\n \
         * unknown code as the Rust side does, as an error.\n \
         */\n\
         #ifndef {GUARD}\n\
         #define {GUARD}"
    )
}

fn cbindgen_config(sources: &[(PathBuf, syn::File)], layouts: &[TypeLayout]) -> cbindgen::Config {
    let mut config = cbindgen::Config {
        language: cbindgen::Language::C,
        cpp_compat: true,
        no_includes: true,
        sys_includes: vec!["stdint.h".into()],
        header: Some(header_comment()),
        trailer: Some(trailer(layouts)),
        after_includes: Some(
            format!(
                "\n{}{}{}{}{}",
                type_names(layouts),
                string_constants(sources),
                qos_constants(),
                rt_status_bits(),
                stage_indices()
            )
            .trim_end()
            .to_owned(),
        ),
        ..Default::default()
    };
    config.export.prefix = Some(PREFIX.into());
    config.export.include = layouts
        .iter()
        .map(|t| t.name.to_owned())
        .chain(code_enum_names(sources))
        .collect();
    // No opaque declarations: a type that is not on the wire has no business in the header.
    config.export.item_types = vec![
        cbindgen::ItemType::Constants,
        cbindgen::ItemType::Enums,
        cbindgen::ItemType::Structs,
    ];
    config.export.rename = module_constant_renames(sources).into_iter().collect();
    config.enumeration.prefix_with_name = true;
    config
}

#[test]
fn rustdoc_links_become_code_spans() {
    assert_eq!(
        plain_links("A [`Mode`](super::Mode) code, see [`flags`] and [`A::b`]; [x] stays."),
        "A `Mode` code, see `flags` and `A::b`; [x] stays."
    );
    assert_eq!(plain_links("open [`end"), "open [`end");
}

#[test]
fn the_checked_in_header_is_the_rendered_one() {
    let rendered = render_header();
    let path = header_path();
    if std::env::var_os("BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &rendered).unwrap();
    }
    let shipped = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; create it with {BLESS_COMMAND}", path.display()));
    if shipped != rendered {
        let first = shipped
            .lines()
            .zip(rendered.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| shipped.lines().count().min(rendered.lines().count()));
        panic!(
            "{} is not what client-lib's sources render; first difference at line {}:\n\
             checked in: {:?}\nrendered:   {:?}\nregenerate with {BLESS_COMMAND}",
            path.display(),
            first + 1,
            shipped.lines().nth(first),
            rendered.lines().nth(first),
        );
    }
}
