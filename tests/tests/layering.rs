//! Module layering: within each crate, the modules form floors that only look down (the module
//! dependency graph has no cycle).
//!
//! An edge `a → b` is a path in `a`'s code that names module `b` or an item in it:
//! `crate::b::…`, `$crate::b::…`, `super::…`, `use crate::{b, …}`. The module tree itself
//! (`mod b;` declarations) is not an edge; a re-export (`pub use b::X;`) is. Comments, doc
//! comments, string literals and `#[cfg(test)]` items (unit tests may reach anywhere) are
//! ignored. A path resolves to the deepest module file it names, so `crate::kernels::gemm::LANES`
//! is an edge to `kernels::gemm` and `crate::kernels::mish` (a re-export) an edge to the
//! `kernels` facade.
//!
//! Between crates, the same rule: each crate sits on a floor ([`CRATE_FLOORS`]) and depends —
//! with its tests, examples and benches — only on crates on lower floors.
//!
//! `cargo test --release -p wrist-tests --test layering -- --nocapture` prints each crate's
//! floors (floor 0 uses nothing of its crate; every module uses only modules on lower floors).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates whose layering is checked, as `src` folders relative to the workspace root.
const CRATES: &[&str] = &["runtime/src", "convert/src", "firmware-sim/src"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Module path of a source file relative to `src` ("" for the crate root).
fn module_of(rel: &Path) -> String {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if !(stem == "mod" || (parts.is_empty() && (stem == "lib" || stem == "main"))) {
        parts.push(stem.to_string());
    }
    parts.join("::")
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs")
            // main.rs beside lib.rs is a separate binary crate that uses the library by name
            && !(p.file_name().is_some_and(|n| n == "main.rs") && dir.join("lib.rs").exists())
        {
            out.push(p);
        }
    }
}

/// Removes comments and the contents of string and char literals, keeping line structure.
fn strip_comments_and_strings(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if b[i] == b'\n' {
                        out.push('\n');
                    }
                    i += 1;
                }
            }
        } else if c == b'r' && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#')) && {
            // raw string r"…" / r#"…"# (not an identifier ending in r)
            let prev_ident = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
            let mut j = i + 1;
            while b.get(j) == Some(&b'#') {
                j += 1;
            }
            !prev_ident && b.get(j) == Some(&b'"')
        } {
            let mut j = i + 1;
            let mut hashes = 0;
            while b[j] == b'#' {
                hashes += 1;
                j += 1;
            }
            j += 1; // opening quote
            out.push_str("\"\"");
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|k| b.get(j + 1 + k) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                if b[j] == b'\n' {
                    out.push('\n');
                }
                j += 1;
            }
            i = j;
        } else if c == b'"' {
            out.push_str("\"\"");
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                if i < b.len() && b[i] == b'\n' {
                    out.push('\n');
                }
                i += 1;
            }
            i += 1;
        } else if c == b'\'' {
            // char literal ('x', '\n', '\u{..}') or a lifetime ('a)
            let is_char = matches!(
                (b.get(i + 1), b.get(i + 2)),
                (Some(b'\\'), _) | (Some(_), Some(b'\''))
            );
            if is_char {
                i += 1;
                while i < b.len() && b[i] != b'\'' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i += 1;
                out.push_str("' '");
            } else {
                out.push('\'');
                i += 1;
            }
        } else {
            out.push(c as char);
            i += 1;
        }
    }
    out
}

/// Blanks every item annotated `#[cfg(test)]` (or `#[cfg(all(test, …))]`): unit tests may use
/// anything in their crate.
fn strip_test_items(code: &str) -> String {
    let lines: Vec<&str> = code.lines().collect();
    let mut keep = vec![true; lines.len()];
    let mut i = 0;
    while i < lines.len() {
        let t = lines[i].trim();
        if t.starts_with("#[cfg(test)]") || t.starts_with("#[cfg(all(test") {
            // skip attributes, then the item: up to its `;` or its balanced `{ … }`
            let mut j = i;
            let mut depth: i64 = 0;
            let mut opened = false;
            loop {
                keep[j] = false;
                let l = lines[j];
                let rest = if j == i {
                    &l[l.find(']').map_or(0, |p| p + 1)..]
                } else {
                    l
                };
                for ch in rest.chars() {
                    match ch {
                        '{' => {
                            depth += 1;
                            opened = true;
                        }
                        '}' => depth -= 1,
                        _ => {}
                    }
                }
                let attr_only = rest.trim().is_empty() || rest.trim().starts_with("#[");
                if (opened && depth <= 0)
                    || (!opened && !attr_only && rest.trim_end().ends_with(';'))
                {
                    break;
                }
                j += 1;
                if j >= lines.len() {
                    break;
                }
            }
            i = j + 1;
        } else {
            i += 1;
        }
    }
    lines
        .iter()
        .zip(&keep)
        .map(|(l, &k)| if k { *l } else { "" })
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Parses a path's segments after `crate::` / `super::` from `chars[*i..]` (already resolved to
/// `base`), pushing each path it names; a `{ … }` group names one path per entry, nested
/// groups included.
fn parse_path(
    chars: &[char],
    i: &mut usize,
    base: Vec<String>,
    ln: usize,
    out: &mut Vec<(usize, Vec<String>)>,
) {
    let mut path = base;
    let mut seg = String::new();
    while *i < chars.len() {
        let c = chars[*i];
        if is_ident(c) {
            seg.push(c);
            *i += 1;
        } else if c == ':' && chars.get(*i + 1) == Some(&':') {
            path.push(std::mem::take(&mut seg));
            *i += 2;
        } else {
            break;
        }
    }
    if !seg.is_empty() {
        path.push(seg);
        out.push((ln, path));
        return;
    }
    if chars.get(*i) != Some(&'{') {
        out.push((ln, path));
        return;
    }
    // a group: each entry is a path relative to `path`
    *i += 1;
    loop {
        while *i < chars.len() && (chars[*i].is_whitespace() || chars[*i] == ',') {
            *i += 1;
        }
        match chars.get(*i) {
            None => return,
            Some('}') => {
                *i += 1;
                return;
            }
            Some(&c) if is_ident(c) || c == '{' => {
                let before = out.len();
                parse_path(chars, i, path.clone(), ln, out);
                // `self` names the group's own module
                for (_, p) in &mut out[before..] {
                    if p.last().is_some_and(|s| s == "self") {
                        p.pop();
                    }
                }
                // skip `as name`, `*` and anything else up to the next entry
                while *i < chars.len() && chars[*i] != ',' && chars[*i] != '}' {
                    *i += 1;
                }
            }
            Some(_) => *i += 1,
        }
    }
}

/// The module paths (as segment lists, absolute from the crate root) that `code` names.
fn referenced_paths(code: &str, module: &str) -> Vec<(usize, Vec<String>)> {
    let mut out = Vec::new();
    for (ln, line) in code.lines().enumerate() {
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let starts_word = i == 0 || !(is_ident(chars[i - 1]) || chars[i - 1] == ':');
            let rest: String = chars[i..].iter().take(7).collect();
            if starts_word && (rest == "crate::" || rest == "super::") {
                let mut base: Vec<String> = Vec::new();
                if rest == "super::" {
                    base = module
                        .split("::")
                        .filter(|s| !s.is_empty())
                        .map(String::from)
                        .collect();
                    base.pop();
                }
                i += 7;
                while chars[i..].iter().take(7).collect::<String>() == "super::" {
                    base.pop();
                    i += 7;
                }
                parse_path(&chars, &mut i, base, ln + 1, &mut out);
            } else {
                i += 1;
            }
        }
    }
    out
}

/// Also `pub use child::X;` / `use child::X` inside a facade: relative paths to child modules.
fn relative_uses(
    code: &str,
    module: &str,
    modules: &BTreeSet<String>,
) -> Vec<(usize, Vec<String>)> {
    let mut out = Vec::new();
    for (ln, line) in code.lines().enumerate() {
        let t = line.trim_start();
        let t = t.strip_prefix("pub ").unwrap_or(t);
        let t = t.strip_prefix("pub(crate) ").unwrap_or(t);
        if let Some(rest) = t.strip_prefix("use ") {
            let first: String = rest.chars().take_while(|&c| is_ident(c)).collect();
            let mut p: Vec<String> = module
                .split("::")
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect();
            p.push(first);
            if modules.contains(&p.join("::")) {
                out.push((ln + 1, p));
            }
        }
    }
    out
}

/// The deepest known module that `path` names.
fn resolve(path: &[String], modules: &BTreeSet<String>) -> String {
    for n in (0..=path.len()).rev() {
        let m = path[..n].join("::");
        if modules.contains(&m) {
            return m;
        }
    }
    String::new()
}

struct Graph {
    /// module → (module it uses → first place it does: file:line)
    edges: BTreeMap<String, BTreeMap<String, String>>,
}

fn graph(src: &Path) -> Graph {
    let mut files = Vec::new();
    rs_files(src, &mut files);
    // a `tests` module in a file of its own (`#[cfg(test)] mod tests;`) is a unit-test item
    // like an inline one: ignored
    let mods: Vec<(String, PathBuf)> = files
        .iter()
        .map(|f| (module_of(f.strip_prefix(src).unwrap()), f.clone()))
        .filter(|(m, _)| m != "tests" && !m.ends_with("::tests"))
        .collect();
    let modules: BTreeSet<String> = mods.iter().map(|(m, _)| m.clone()).collect();
    // `#[macro_export] macro_rules! name` is reached as `crate::name` but is defined (and
    // depends on what it names) in its own module
    let mut macros: BTreeMap<String, String> = BTreeMap::new();
    for (m, f) in &mods {
        let text = std::fs::read_to_string(f).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (k, l) in lines.iter().enumerate() {
            if l.trim_start().starts_with("#[macro_export]") {
                if let Some(def) = lines[k..].iter().find(|l| l.contains("macro_rules!")) {
                    let name: String = def
                        .split("macro_rules!")
                        .nth(1)
                        .unwrap_or("")
                        .trim()
                        .chars()
                        .take_while(|&c| is_ident(c))
                        .collect();
                    macros.insert(name, m.clone());
                }
            }
        }
    }
    let mut edges = BTreeMap::new();
    for (m, f) in &mods {
        let text = std::fs::read_to_string(f).unwrap();
        let code = strip_test_items(&strip_comments_and_strings(&text));
        let mut e: BTreeMap<String, String> = BTreeMap::new();
        let mut refs = referenced_paths(&code, m);
        refs.extend(relative_uses(&code, m, &modules));
        for (ln, p) in refs {
            let mut to = resolve(&p, &modules);
            if to.is_empty() && p.len() == 1 {
                if let Some(def) = macros.get(&p[0]) {
                    to = def.clone();
                }
            }
            if &to == m {
                continue;
            }
            let rel = f.strip_prefix(root()).unwrap_or(f).display().to_string();
            e.entry(to).or_insert(format!("{rel}:{ln}"));
        }
        edges.insert(m.clone(), e);
    }
    Graph { edges }
}

/// Floors (longest path to a sink), or a cycle.
fn floors(g: &Graph) -> Result<BTreeMap<String, usize>, Vec<String>> {
    fn visit(
        g: &Graph,
        m: &str,
        state: &mut BTreeMap<String, u8>,
        floor: &mut BTreeMap<String, usize>,
        stack: &mut Vec<String>,
    ) -> Result<usize, Vec<String>> {
        match state.get(m) {
            Some(2) => return Ok(floor[m]),
            Some(1) => {
                let start = stack.iter().position(|s| s == m).unwrap();
                let mut cyc = stack[start..].to_vec();
                cyc.push(m.to_string());
                return Err(cyc);
            }
            _ => {}
        }
        state.insert(m.to_string(), 1);
        stack.push(m.to_string());
        let mut f = 0;
        if let Some(es) = g.edges.get(m) {
            for to in es.keys() {
                f = f.max(visit(g, to, state, floor, stack)? + 1);
            }
        }
        stack.pop();
        state.insert(m.to_string(), 2);
        floor.insert(m.to_string(), f);
        Ok(f)
    }
    let mut state = BTreeMap::new();
    let mut floor = BTreeMap::new();
    for m in g.edges.keys() {
        visit(g, m, &mut state, &mut floor, &mut Vec::new())?;
    }
    Ok(floor)
}

fn name(m: &str) -> &str {
    if m.is_empty() {
        "(crate root)"
    } else {
        m
    }
}

#[test]
fn every_crate_is_layered_without_cycles() {
    let mut failures = Vec::new();
    for krate in CRATES {
        let g = graph(&root().join(krate));
        match floors(&g) {
            Ok(fl) => {
                let top = fl.values().copied().max().unwrap_or(0);
                println!("{krate}: {} modules on {} floors", fl.len(), top + 1);
                for f in 0..=top {
                    let on: Vec<&str> = fl
                        .iter()
                        .filter(|(_, &v)| v == f)
                        .map(|(m, _)| name(m))
                        .collect();
                    println!("  floor {f}: {}", on.join(", "));
                }
            }
            Err(cyc) => {
                let mut s = format!("{krate}: modules depend on each other in a circle:\n");
                for w in cyc.windows(2) {
                    let at = &g.edges[&w[0]][&w[1]];
                    s += &format!("  {} → {}   ({at})\n", name(&w[0]), name(&w[1]));
                }
                failures.push(s);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The crates, bottom up: a crate may depend (normal, dev or build dependency, so its tests,
/// examples and benches too) only on crates on lower floors. `(manifest folder, package name,
/// floor)`; every workspace member and the two crates with their own workspace (`python`,
/// `fuzz`) must be listed.
const CRATE_FLOORS: &[(&str, &str, u32)] = &[
    ("runtime", "wrist-runtime", 0),
    ("benches/nostd-time", "wrist-nostd-time", 1),
    ("convert", "wrist-convert", 1),
    ("firmware-sim", "firmware-sim", 2),
    ("python", "wrist-python", 2),
    ("tests", "wrist-tests", 3),
    ("benches", "wrist-benches", 3),
    ("fuzz", "wrist-fuzz", 3),
    ("capi", "wrist-capi", 4),
];

/// The package names a manifest depends on, from every `[…dependencies]` table.
fn manifest_deps(toml: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_deps = false;
    for line in toml.lines() {
        let l = line.trim();
        if l.starts_with('[') {
            let t = l.trim_matches(|c| c == '[' || c == ']');
            in_deps = t == "dependencies"
                || t.ends_with(".dependencies")
                || t.ends_with("dev-dependencies")
                || t.ends_with("build-dependencies");
            continue;
        }
        if in_deps && !l.starts_with('#') {
            if let Some((k, v)) = l.split_once('=') {
                let key = k.trim().split('.').next().unwrap_or("").trim_matches('"');
                // `alias = { package = "real-name", … }` depends on real-name
                let pkg = v
                    .split_once("package")
                    .and_then(|(_, r)| r.split('"').nth(1))
                    .unwrap_or(key);
                out.push(pkg.to_string());
            }
        }
    }
    out
}

/// `use`-able crate names (`wrist_runtime`, `firmware_sim`, …) that a source file names.
fn crates_named(src: &str) -> BTreeSet<String> {
    let code = strip_comments_and_strings(src);
    CRATE_FLOORS
        .iter()
        .map(|&(_, n, _)| n.replace('-', "_"))
        .filter(|n| {
            code.match_indices(n.as_str()).any(|(i, _)| {
                let before = code[..i].chars().next_back();
                let after = code[i + n.len()..].chars().next();
                !before.is_some_and(|c| c.is_alphanumeric() || c == '_')
                    && !after.is_some_and(|c| c.is_alphanumeric() || c == '_')
            })
        })
        .collect()
}

#[test]
fn no_crate_depends_on_a_crate_above_it() {
    let floor_of = |pkg: &str| CRATE_FLOORS.iter().find(|c| c.1 == pkg).map(|c| c.2);
    let ws = std::fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let members = ws
        .lines()
        .find(|l| l.trim_start().starts_with("members"))
        .expect("workspace members");
    for m in members.split('"').skip(1).step_by(2) {
        assert!(
            CRATE_FLOORS.iter().any(|c| c.0 == m),
            "workspace member {m} has no floor in CRATE_FLOORS"
        );
    }
    let mut failures = Vec::new();
    for &(dir, pkg, floor) in CRATE_FLOORS {
        let manifest = root().join(dir).join("Cargo.toml");
        let toml = std::fs::read_to_string(&manifest)
            .unwrap_or_else(|e| panic!("{}: {e}", manifest.display()));
        for dep in manifest_deps(&toml) {
            if let Some(f) = floor_of(&dep) {
                if f >= floor {
                    failures.push(format!(
                        "{pkg} (floor {floor}) depends on {dep} (floor {f})"
                    ));
                }
            }
        }
        // what its examples, tests and benches name (cargo lets them use only declared
        // dependencies, but a file can name a crate a feature or path trick smuggles in)
        for sub in ["examples", "tests", "benches", "src"] {
            let mut files = Vec::new();
            let d = root().join(dir).join(sub);
            if d.is_dir() {
                rs_files(&d, &mut files);
            }
            for f in files {
                let src = std::fs::read_to_string(&f).unwrap();
                for c in crates_named(&src) {
                    let named = CRATE_FLOORS
                        .iter()
                        .find(|x| x.1.replace('-', "_") == c)
                        .unwrap();
                    if named.1 != pkg && named.2 >= floor {
                        failures.push(format!(
                            "{} (in {pkg}, floor {floor}) names {c} (floor {})",
                            f.display(),
                            named.2
                        ));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The checker itself: it sees the edges it claims to and flags a circle.
#[test]
fn the_checker_finds_edges_and_circles() {
    let code = strip_test_items(&strip_comments_and_strings(
        "use crate::a::{B, c::D};\n// crate::zzz::no\nfn f() { let s = \"crate::yyy\"; super::e::g(); }\n#[cfg(test)]\nmod tests {\n    use crate::t::x;\n}\nuse crate::{h, i::{self, j as k}};\n",
    ));
    let refs: Vec<String> = referenced_paths(&code, "m::n")
        .into_iter()
        .map(|(_, p)| p.join("::"))
        .collect();
    assert_eq!(
        refs,
        ["a::B", "a::c::D", "m::e::g", "h", "i", "i::j"],
        "{code}"
    );
    let mut g = Graph {
        edges: BTreeMap::new(),
    };
    for (a, b) in [("x", "y"), ("y", "z"), ("z", "x")] {
        g.edges
            .entry(a.into())
            .or_default()
            .insert(b.into(), String::new());
    }
    assert!(floors(&g).is_err());
    g.edges.get_mut("z").unwrap().clear();
    assert_eq!(floors(&g).unwrap()["x"], 2);
}
