//! The C header against the Rust wire. `tests/c/layout.c`, compiled by the machine's C
//! compiler against `client-lib/include/balance_client.h`, prints the layout C gives every
//! message; it must equal what rustc compiled (`balance_client::wire_layout`) type by type and
//! field by field, in both directions, with the same iceoryx2 type names. The header is also
//! compiled as C++17, as a C++ driver includes it, and must refuse to compile where a packing
//! pragma would shift its fields.
//!
//! The compilers are `$CC` and `$CXX`, or `cc` and `c++`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Output};

use balance_client::wire_layout;
use balance_tests::workspace;
use serde_json::Value;

const C_FLAGS: [&str; 5] = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic"];
const CXX_FLAGS: [&str; 5] = ["-std=c++17", "-Wall", "-Wextra", "-Werror", "-pedantic"];

fn include_dir() -> PathBuf {
    workspace().join("client-lib/include")
}

fn out_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_header")
}

fn compiler(var: &str, default: &str) -> String {
    std::env::var(var)
        .ok()
        .filter(|c| !c.is_empty())
        .unwrap_or_else(|| default.to_owned())
}

/// Runs a compiler; `Err` with its command line and diagnostics when it fails.
fn compile(compiler: &str, args: &[&str]) -> Result<Output, String> {
    let out = Command::new(compiler)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the compiler {compiler:?}: {e}"));
    if out.status.success() {
        Ok(out)
    } else {
        Err(format!(
            "{compiler} {} failed ({}):\n{}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The layout JSON of tests/c/layout.c, as C compiled it.
fn c_layout() -> Value {
    std::fs::create_dir_all(out_dir()).unwrap();
    let exe = out_dir().join("layout");
    let source = workspace().join("tests/c/layout.c");
    let include = format!("-I{}", include_dir().display());
    let (source, exe_arg) = (source.display().to_string(), exe.display().to_string());
    let args: Vec<&str> = C_FLAGS
        .iter()
        .copied()
        .chain([include.as_str(), source.as_str(), "-o", exe_arg.as_str()])
        .collect();
    compile(&compiler("CC", "cc"), &args).unwrap_or_else(|e| panic!("{e}"));
    let out = Command::new(&exe).output().unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        exe.display(),
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{} printed no JSON ({e}):\n{}",
            exe.display(),
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn rust_layout() -> Value {
    serde_json::from_str(&wire_layout::all_json()).unwrap()
}

fn by_name(list: &Value) -> BTreeMap<String, &Value> {
    list.as_array()
        .expect("a JSON array")
        .iter()
        .map(|v| (v["name"].as_str().unwrap().to_owned(), v))
        .collect()
}

/// A line of `found` for every name only one side has: `{at}{name}: {rust_only}` for the
/// names only `rust` has, `{at}{name}: {c_only}` for those only `c` has.
fn one_sided(
    found: &mut Vec<String>,
    at: &str,
    (rust, c): (&BTreeMap<String, &Value>, &BTreeMap<String, &Value>),
    rust_only: &str,
    c_only: &str,
) {
    for name in rust.keys().filter(|n| !c.contains_key(*n)) {
        found.push(format!("{at}{name}: {rust_only}"));
    }
    for name in c.keys().filter(|n| !rust.contains_key(*n)) {
        found.push(format!("{at}{name}: {c_only}"));
    }
}

/// A line of `found` for every key of `keys` whose value differs: `{at}.{key}: Rust …, C …`.
fn unequal(found: &mut Vec<String>, at: &str, rust: &Value, c: &Value, keys: [&str; 3]) {
    for key in keys {
        if rust[key] != c[key] {
            found.push(format!("{at}.{key}: Rust {}, C {}", rust[key], c[key]));
        }
    }
}

/// Every way the C layout differs from the Rust one, each naming the type and field.
fn differences(rust: &Value, c: &Value) -> Vec<String> {
    let (rust, c) = (by_name(rust), by_name(c));
    let mut found = Vec::new();
    one_sided(
        &mut found,
        "",
        (&rust, &c),
        "in Rust's wire_layout, not printed by layout.c",
        "printed by layout.c, not in Rust's wire_layout",
    );
    for (name, r) in &rust {
        let Some(c) = c.get(name) else { continue };
        unequal(&mut found, name, r, c, ["type_name", "size", "align"]);
        let (r_fields, c_fields) = (&r["fields"], &c["fields"]);
        let (r_by, c_by) = (by_name(r_fields), by_name(c_fields));
        one_sided(
            &mut found,
            &format!("{name}."),
            (&r_by, &c_by),
            "in Rust, not in the C struct's list",
            "in the C struct's list, not in Rust",
        );
        for (field, rf) in &r_by {
            let Some(cf) = c_by.get(field) else { continue };
            unequal(
                &mut found,
                &format!("{name}.{field}"),
                rf,
                cf,
                ["offset", "size", "align"],
            );
        }
        let order = |fields: &Value| -> Vec<String> {
            let mut names: Vec<(u64, String)> = fields
                .as_array()
                .unwrap()
                .iter()
                .map(|f| (f["offset"].as_u64().unwrap(), f["name"].to_string()))
                .collect();
            names.sort();
            names.into_iter().map(|(_, n)| n).collect()
        };
        if order(r_fields) != order(c_fields) {
            found.push(format!(
                "{name}: fields in another order (Rust {:?}, C {:?})",
                order(r_fields),
                order(c_fields)
            ));
        }
    }
    found
}

#[test]
fn every_message_has_the_same_layout_in_c_as_in_rust() {
    let (rust, c) = (rust_layout(), c_layout());
    let found = differences(&rust, &c);
    assert!(
        found.is_empty(),
        "client-lib/include/balance_client.h (through tests/c/layout.c) differs from the Rust \
         wire:\n  {}\nRegenerate the header (BLESS=1 cargo test -p balance-client --test \
         c_header) and list new fields in tests/c/layout.c",
        found.join("\n  ")
    );
    assert_eq!(
        by_name(&c).len(),
        wire_layout::all().len(),
        "every type, once"
    );
}

#[test]
fn a_drifted_field_or_type_is_reported_by_name() {
    let rust = rust_layout();
    let mut c = rust.clone();
    let types = c.as_array_mut().unwrap();
    let state = types
        .iter_mut()
        .find(|t| t["name"] == "StateSample")
        .unwrap();
    state["fields"][3]["offset"] = 28.into();
    state["fields"].as_array_mut().unwrap().remove(10);
    state["type_name"] = "balanced.StateSample.v0".into();
    types.retain(|t| t["name"] != "TraceBatch");
    let found = differences(&rust, &c);
    let expect = [
        "TraceBatch: in Rust's wire_layout, not printed by layout.c",
        "StateSample.type_name: Rust \"balanced.StateSample.v1\", C \"balanced.StateSample.v0\"",
        "StateSample._reserved: in Rust, not in the C struct's list",
        "StateSample.x_m.offset: Rust 24, C 28",
    ];
    for e in expect {
        assert!(found.iter().any(|f| f == e), "{e:?} not in {found:#?}");
    }
    assert!(differences(&rust, &rust).is_empty());
}

#[test]
fn a_cxx_driver_can_include_the_header() {
    let header = include_dir().join("balance_client.h").display().to_string();
    let args: Vec<&str> = CXX_FLAGS
        .iter()
        .copied()
        .chain(["-fsyntax-only", "-x", "c++", header.as_str()])
        .collect();
    compile(&compiler("CXX", "c++"), &args).unwrap_or_else(|e| panic!("{e}"));
}

/// A vendor header that packs its structs and forgets to pop the pragma would shift every
/// field of ours: the header's layout checks must stop that build, in C and in C++.
#[test]
fn a_packing_pragma_before_the_include_fails_the_build() {
    std::fs::create_dir_all(out_dir()).unwrap();
    let source = out_dir().join("packed.c");
    std::fs::write(
        &source,
        "#pragma pack(push, 4)\n#include \"balance_client.h\"\n#pragma pack(pop)\n",
    )
    .unwrap();
    let include = format!("-I{}", include_dir().display());
    let source = source.display().to_string();
    for (compiler, flags, language) in [
        (compiler("CC", "cc"), C_FLAGS, "c"),
        (compiler("CXX", "c++"), CXX_FLAGS, "c++"),
    ] {
        let args: Vec<&str> = flags
            .iter()
            .copied()
            .chain(["-fsyntax-only", "-x", language, &include, &source])
            .collect();
        let error = compile(&compiler, &args).expect_err("a packed include must not compile");
        assert!(
            error.contains("balanced_StateSample is not laid out as the Rust wire type"),
            "{error}"
        );
    }
}
