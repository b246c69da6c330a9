//! The workspace's module graph has no cycles: in every crate, module A using module B (a
//! `crate::B` path outside comments and outside the test modules) means B does not use A,
//! directly or through others. A cycle is reported with its modules in order.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates checked, by their `src` folders (relative to the workspace root).
const CRATES: [&str; 9] = [
    "proto/src",
    "sim/src",
    "cli/src",
    "server/src",
    "client-rs/src",
    "learner/src",
    "planners/src",
    "tests/src",
    "trainer/src",
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_owned()
}

/// The module name of a file under `src` (`a.rs` and `a/mod.rs` are `a`; `a/b.rs` is `a`, its
/// parent's, since a child module is part of its parent here).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel.components().next()?.as_os_str().to_str()?;
    let name = first.strip_suffix(".rs").unwrap_or(first);
    (!matches!(name, "lib" | "main" | "bin")).then(|| name.to_owned())
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The text of `file` that counts: without comments and without the `#[cfg(test)]` module at
/// its end (the test modules may use anything).
fn code(text: &str) -> String {
    let body = match text.find("#[cfg(test)]\nmod tests") {
        Some(i) => &text[..i],
        None => text,
    };
    body.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `crate::NAME` paths in `code`, and the modules named in `use crate::{a, b::c}` groups.
fn uses(code: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            for part in inner.split(',') {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if modules.contains(&name) {
                    out.insert(name);
                }
            }
            continue;
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if modules.contains(&name) {
            out.insert(name);
        }
    }
    out
}

fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: BTreeSet<String> = files.iter().filter_map(|f| module_of(src, f)).collect();
    let mut g: BTreeMap<String, BTreeSet<String>> = modules
        .iter()
        .map(|m| (m.clone(), BTreeSet::new()))
        .collect();
    for f in &files {
        let Some(m) = module_of(src, f) else {
            continue;
        };
        let text = std::fs::read_to_string(f).expect("a readable source file");
        let mut used = uses(&code(&text), &modules);
        used.remove(&m);
        g.entry(m).or_default().extend(used);
    }
    g
}

/// A cycle of `g`, if any, as the modules along it (first repeated at the end).
fn cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(m.to_owned(), 1);
        path.push(m.to_owned());
        for n in g.get(m).into_iter().flatten() {
            match state.get(n.as_str()).copied().unwrap_or(0) {
                1 => {
                    let at = path.iter().position(|p| p == n).unwrap_or(0);
                    let mut c = path[at..].to_vec();
                    c.push(n.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(n, g, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(m.to_owned(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in g.keys() {
        if state.get(m.as_str()).copied().unwrap_or(0) == 0
            && let Some(c) = visit(m, g, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn no_crate_has_a_module_cycle() {
    let mut found = Vec::new();
    for c in CRATES {
        let src = root().join(c);
        assert!(src.is_dir(), "{} is not a folder", src.display());
        if let Some(cy) = cycle(&graph(&src)) {
            found.push(format!("{c}: {}", cy.join(" → ")));
        }
    }
    assert!(found.is_empty(), "module cycles:\n{}", found.join("\n"));
}

/// Every workspace member with a `src` folder is checked: a new crate cannot be left out.
#[test]
fn every_crate_of_the_workspace_is_checked() {
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).expect("Cargo.toml");
    let line = manifest
        .lines()
        .find(|l| l.trim_start().starts_with("members"))
        .expect("a members list");
    let list = line
        .split_once('[')
        .and_then(|(_, r)| r.split_once(']'))
        .expect("[...]")
        .0;
    let members: Vec<&str> = list
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .filter(|m| !m.is_empty())
        .collect();
    assert!(members.len() >= 7, "{members:?}");
    for m in members {
        let src = format!("{m}/src");
        if root().join(&src).is_dir() {
            assert!(
                CRATES.contains(&src.as_str()),
                "{src} is not in layout.rs's CRATES"
            );
        }
    }
}

#[test]
fn the_checker_finds_a_cycle_and_reads_use_groups() {
    let modules: BTreeSet<String> = ["a", "b", "c"].map(String::from).into();
    let a = uses(&code("use crate::{b::X, c};\n// crate::a\n"), &modules);
    assert_eq!(a, ["b", "c"].map(String::from).into());
    let tests_only = code("fn f() {}\n#[cfg(test)]\nmod tests {\n    use crate::b;\n}\n");
    assert!(uses(&tests_only, &modules).is_empty());
    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a".to_owned(), ["b".to_owned()].into()),
        ("b".to_owned(), ["c".to_owned()].into()),
        ("c".to_owned(), ["a".to_owned()].into()),
    ]
    .into();
    assert_eq!(cycle(&g).expect("a cycle"), ["a", "b", "c", "a"]);
    let acyclic: BTreeMap<String, BTreeSet<String>> = [
        ("a".to_owned(), ["b".to_owned(), "c".to_owned()].into()),
        ("b".to_owned(), ["c".to_owned()].into()),
        ("c".to_owned(), BTreeSet::new()),
    ]
    .into();
    assert_eq!(cycle(&acyclic), None);
}
