//! No import cycles between the files of any crate: every `crate::…` and `super::…`
//! path in a source file (comments and the trailing `mod tests` left out) is an edge
//! from its file's module to the deepest module file the path names; a module's own
//! submodules and ancestors do not count. The test fails naming every cycle.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

/// The root package (the `armada` binary) is the workspace's root.
fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Folders holding a `Cargo.toml` and a `src/`, outside build outputs.
fn crates(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    if dir.join("Cargo.toml").is_file() && dir.join("src").is_dir() {
        out.push(dir.to_path_buf());
    }
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        if p.is_dir()
            && !name.starts_with('.')
            && !["target", "src", "shared"].contains(&name.as_str())
        {
            crates(&p, out);
        }
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir)
        .expect("readable source folder")
        .flatten()
    {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module a file defines, and whether its children live beside it (`mod.rs`,
/// `lib.rs`, `main.rs`).
fn module_of(src: &Path, file: &Path) -> (Module, bool) {
    let rel = file.strip_prefix(src).expect("file under src");
    let mut parts: Module = rel
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().to_string())
        .collect();
    let dir_module = matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    );
    if dir_module {
        parts.pop();
    }
    (parts, dir_module)
}

/// The code of a file without comment lines and without its trailing test module.
fn code(text: &str) -> String {
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect();
    let mut out = String::new();
    for (i, l) in lines.iter().enumerate() {
        if l.trim() == "#[cfg(test)]"
            && lines
                .get(i + 1)
                .is_some_and(|n| n.trim_start().starts_with("mod tests"))
        {
            break;
        }
        out.push_str(l);
        out.push('\n');
    }
    out
}

fn ident_at(s: &[u8], mut i: usize) -> (String, usize) {
    let start = i;
    while i < s.len() && (s[i].is_ascii_alphanumeric() || s[i] == b'_') {
        i += 1;
    }
    (String::from_utf8_lossy(&s[start..i]).to_string(), i)
}

/// Every path that starts with `crate::` or `super::`, as (base, segments): `base` is
/// `None` for `crate`, else the number of `super`s. A `::{a::b, c}` group yields one path
/// per item.
fn paths(code: &str) -> Vec<(Option<usize>, Vec<String>)> {
    let s = code.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    while i < s.len() {
        let boundary =
            i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_' || s[i - 1] == b':');
        let rest = &s[i..];
        let (base, skip) = if boundary && rest.starts_with(b"crate::") {
            (Some(None), 7)
        } else if boundary && rest.starts_with(b"super::") {
            (Some(Some(1)), 7)
        } else {
            (None, 0)
        };
        let Some(mut base) = base else {
            i += 1;
            continue;
        };
        let mut j = i + skip;
        while s[j..].starts_with(b"super::") {
            base = base.map(|n| n + 1);
            j += 7;
        }
        let mut segs = vec![];
        collect(s, j, &mut segs, base, &mut out);
        i = j.max(i + 1);
    }
    out
}

/// Reads `ident(::ident)*` from `j`, descending into `{…}` groups.
fn collect(
    s: &[u8],
    mut j: usize,
    segs: &mut Vec<String>,
    base: Option<usize>,
    out: &mut Vec<(Option<usize>, Vec<String>)>,
) -> usize {
    loop {
        if j < s.len() && s[j] == b'{' {
            j += 1;
            loop {
                while j < s.len() && (s[j] as char).is_whitespace() {
                    j += 1;
                }
                if j >= s.len() || s[j] == b'}' {
                    return j + 1;
                }
                let mut inner = segs.clone();
                j = collect(s, j, &mut inner, base, out);
                while j < s.len() && s[j] != b',' && s[j] != b'}' {
                    j += 1;
                }
                if j < s.len() && s[j] == b',' {
                    j += 1;
                }
            }
        }
        let (id, k) = ident_at(s, j);
        if id.is_empty() {
            out.push((base, segs.clone()));
            return j;
        }
        segs.push(id);
        j = k;
        if s[j..].starts_with(b"::") {
            j += 2;
        } else {
            out.push((base, segs.clone()));
            return j;
        }
    }
}

fn cycles_in(krate: &Path) -> Vec<Vec<String>> {
    let src = krate.join("src");
    let mut files = vec![];
    rust_files(&src, &mut files);
    let mut modules: BTreeMap<Module, (PathBuf, bool)> = BTreeMap::new();
    for f in files {
        let (m, dir) = module_of(&src, &f);
        modules.insert(m, (f, dir));
    }
    let resolve = |path: &[String]| -> Option<Module> {
        (0..=path.len())
            .rev()
            .map(|k| path[..k].to_vec())
            .find(|p| modules.contains_key(p))
    };
    let mut edges: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (m, (file, dir)) in &modules {
        let text = std::fs::read_to_string(file).expect("readable source file");
        let here: Module = if *dir {
            m.clone()
        } else {
            m[..m.len().saturating_sub(1)].to_vec()
        };
        for (base, segs) in paths(&code(&text)) {
            let mut full = match base {
                None => vec![],
                Some(n) => here[..here.len().saturating_sub(n - 1)].to_vec(),
            };
            full.extend(segs);
            if let Some(t) = resolve(&full)
                && &t != m
                && !(t.len() < m.len() && m.starts_with(&t))
            {
                edges.entry(m.clone()).or_default().insert(t);
            }
        }
    }
    strongly_connected(&modules.keys().cloned().collect::<Vec<_>>(), &edges)
        .into_iter()
        .filter(|c| c.len() > 1)
        .map(|c| c.iter().map(|m| m.join("::")).collect())
        .collect()
}

/// Tarjan's strongly connected components.
fn strongly_connected(
    nodes: &[Module],
    edges: &BTreeMap<Module, BTreeSet<Module>>,
) -> Vec<Vec<Module>> {
    struct T<'a> {
        edges: &'a BTreeMap<Module, BTreeSet<Module>>,
        index: BTreeMap<Module, usize>,
        low: BTreeMap<Module, usize>,
        stack: Vec<Module>,
        on: BTreeSet<Module>,
        next: usize,
        out: Vec<Vec<Module>>,
    }
    fn visit(t: &mut T<'_>, v: &Module) {
        t.index.insert(v.clone(), t.next);
        t.low.insert(v.clone(), t.next);
        t.next += 1;
        t.stack.push(v.clone());
        t.on.insert(v.clone());
        let targets: Vec<Module> = t
            .edges
            .get(v)
            .map(|s| s.iter().cloned().collect())
            .unwrap_or_default();
        for w in targets {
            if !t.index.contains_key(&w) {
                visit(t, &w);
                let l = t.low[v].min(t.low[&w]);
                t.low.insert(v.clone(), l);
            } else if t.on.contains(&w) {
                let l = t.low[v].min(t.index[&w]);
                t.low.insert(v.clone(), l);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = vec![];
            while let Some(w) = t.stack.pop() {
                t.on.remove(&w);
                let done = &w == v;
                comp.push(w);
                if done {
                    break;
                }
            }
            t.out.push(comp);
        }
    }
    let mut t = T {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: vec![],
        on: BTreeSet::new(),
        next: 0,
        out: vec![],
    };
    for n in nodes {
        if !t.index.contains_key(n) {
            visit(&mut t, n);
        }
    }
    t.out
}

#[test]
fn no_crate_has_an_import_cycle_between_its_files() {
    let root = workspace_root();
    let mut found = vec![];
    crates(&root, &mut found);
    assert!(
        found.len() >= 8,
        "expected the workspace's crates under {}, found {found:?}",
        root.display()
    );
    let mut report = vec![];
    for k in &found {
        for c in cycles_in(k) {
            report.push(format!(
                "{}: {}",
                k.strip_prefix(&root).unwrap_or(k).display(),
                c.join(" -> ")
            ));
        }
    }
    assert!(report.is_empty(), "import cycles:\n{}", report.join("\n"));
}

#[test]
fn the_scanner_sees_a_cycle_through_a_use_group() {
    let dir = tempfile::tempdir().expect("temp dir");
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("a")).expect("mkdir");
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\n").expect("write");
    std::fs::write(src.join("a/mod.rs"), "pub mod c;\n").expect("write");
    // a::c -> b (through a group and super::super), b -> a::c (through crate::).
    std::fs::write(
        src.join("a/c.rs"),
        "// use crate::nothing;\nuse super::super::{b::B, a};\npub struct C;\n",
    )
    .expect("write");
    std::fs::write(src.join("b.rs"), "pub struct B(crate::a::c::C);\n").expect("write");
    let cycles = cycles_in(dir.path());
    assert_eq!(cycles.len(), 1, "{cycles:?}");
    let mut names = cycles[0].clone();
    names.sort();
    assert_eq!(names, ["a::c", "b"]);
    // Without the back edge there is none.
    std::fs::write(src.join("b.rs"), "pub struct B;\n").expect("write");
    assert!(cycles_in(dir.path()).is_empty());
}
