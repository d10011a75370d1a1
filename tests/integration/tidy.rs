//! Tidy tests (as rust-analyzer has): the rules ARCHITECTURE.md states are checked on the source
//! itself, so the document and the code cannot drift apart.
//!
//! - every module is in the layer table of ARCHITECTURE.md, and imports only modules of a lower
//!   layer (data flows one way: design → field → … → machine → driver/daemon);
//! - a pure module (the pipeline core) does no IO and reads no clock: no `std::fs`, no network,
//!   no processes, no `Instant`/`SystemTime`, no tokio, and no import of an IO-edge module;
//! - every `src/…` path and every type named in the README, ARCHITECTURE.md and `docs/` exists.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::util::repo_root;

/// One row of the layer table: a module (`field`, `machine::brother`), its layer, and its kind.
#[derive(Debug)]
struct Layer {
    module: String,
    rank: u32,
    kind: Kind,
}

/// `pure`: no IO, no clock; `input`: reads the user's files, its types are used by pure modules;
/// `edge`: IO, processes, the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Pure,
    Input,
    Edge,
}

/// The rows of the `## Layers` table of ARCHITECTURE.md: `| rank | `module`, … | pure/edge | …`.
fn layer_table() -> Vec<Layer> {
    let text = read(&repo_root().join("ARCHITECTURE.md"));
    let section = section(&text, "Layers", "ARCHITECTURE.md");
    let mut layers = Vec::new();
    for line in section.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // "| 3 | `design` | edge | …" splits into ["", "3", "`design`", "edge", …].
        let Some(rank) = cells.get(1).and_then(|c| c.parse::<u32>().ok()) else {
            continue;
        };
        let kind = match cells.get(3).copied().unwrap_or("") {
            "pure" => Kind::Pure,
            "input" => Kind::Input,
            "edge" => Kind::Edge,
            other => panic!(
                "ARCHITECTURE.md layer row {line:?}: the kind {other:?} is not 'pure', 'input' \
                 or 'edge'"
            ),
        };
        for module in backticked(cells.get(2).copied().unwrap_or("")) {
            layers.push(Layer { module, rank, kind });
        }
    }
    assert!(
        layers.len() > 10,
        "the layer table of ARCHITECTURE.md was not found or is nearly empty: {layers:?}"
    );
    layers
}

fn backticked(text: &str) -> Vec<String> {
    text.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The text under `## {heading}` of a Markdown `document`, up to the next `## ` heading.
fn section<'a>(text: &'a str, heading: &str, document: &str) -> &'a str {
    let rest = text
        .split(&format!("\n## {heading}"))
        .nth(1)
        .unwrap_or_else(|| panic!("{document} has a '## {heading}' section"));
    rest.split("\n## ").next().unwrap_or(rest)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("list {}: {e}", d.display())) {
            let path = entry.expect("directory entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// `src/machine/brother/session.rs` → `machine::brother::session`; `src/field/mod.rs` → `field`.
fn module_path(file: &Path) -> String {
    let rel = file
        .strip_prefix(repo_root().join("src"))
        .expect("file under src/");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts.join("::")
}

/// The table row that owns a module path: the longest row name that is a prefix of it.
fn owner<'a>(layers: &'a [Layer], path: &str) -> Option<&'a Layer> {
    layers
        .iter()
        .filter(|l| path == l.module || path.starts_with(&format!("{}::", l.module)))
        .max_by_key(|l| l.module.len())
}

/// The source without comments and without `#[cfg(test)]` items (tests may use any module).
fn production_code(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("#[cfg(test)]") {
            // Skip the item that follows: up to its closing brace, or one line for `mod x;`.
            let mut depth = 0i64;
            let mut opened = false;
            for item in lines.by_ref() {
                let code = strip_comment(item);
                depth += code.matches('{').count() as i64 - code.matches('}').count() as i64;
                opened |= code.contains('{');
                if (opened && depth <= 0) || (!opened && code.trim_end().ends_with(';')) {
                    break;
                }
            }
            continue;
        }
        out.push_str(strip_comment(line));
        out.push('\n');
    }
    out
}

fn strip_comment(line: &str) -> &str {
    match line.find("//") {
        // Keep `"http://…"`-like strings: only cut at a `//` not inside a string literal.
        Some(at) if line[..at].matches('"').count() % 2 == 0 => &line[..at],
        _ => line,
    }
}

/// The module paths a file uses through `crate::…` (plain paths and `use crate::{a, b::c}`).
fn crate_references(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        rest = &rest[at + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let path = path_prefix(item.trim());
                if !path.is_empty() {
                    out.insert(path);
                }
            }
        } else {
            let path = path_prefix(rest);
            if !path.is_empty() {
                out.insert(path);
            }
        }
    }
    out
}

/// The leading `a::b::c` of `text` (identifiers joined by `::`).
fn path_prefix(text: &str) -> String {
    let mut parts = Vec::new();
    let mut rest = text;
    loop {
        let ident: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if ident.is_empty() {
            break;
        }
        rest = &rest[ident.len()..];
        parts.push(ident);
        match rest.strip_prefix("::") {
            Some(next) if !next.starts_with('{') => rest = next,
            _ => break,
        }
    }
    parts.join("::")
}

/// What a pure module must not touch: IO, processes, the network and clocks.
const IMPURE: &[&str] = &[
    "std::fs",
    "std::net",
    "std::process",
    "std::env",
    "Instant",
    "SystemTime",
    "tokio",
];

#[test]
fn every_module_is_in_the_layer_table() {
    let layers = layer_table();
    let src = repo_root().join("src");
    let mut missing = Vec::new();
    for entry in std::fs::read_dir(&src).expect("list src/") {
        let path = entry.expect("directory entry").path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().trim_end_matches(".rs").to_string())
            .unwrap_or_default();
        if name == "lib" || name == "main" {
            continue;
        }
        if !layers.iter().any(|l| l.module == name) {
            missing.push(name);
        }
    }
    for layer in &layers {
        let top = layer.module.split("::").collect::<Vec<_>>();
        let dir = src.join(top.join("/"));
        let file = src.join(format!("{}.rs", top.join("/")));
        assert!(
            dir.is_dir() || file.is_file(),
            "ARCHITECTURE.md's layer table names `{}`, which is not in src/",
            layer.module
        );
    }
    assert!(
        missing.is_empty(),
        "src/ modules missing from the layer table of ARCHITECTURE.md: {missing:?} \
         (add a row: its layer, 'pure' or 'edge', and what it does)"
    );
}

#[test]
fn modules_import_only_the_layers_below_them() {
    let layers = layer_table();
    let mut violations = Vec::new();
    for file in rust_files(&repo_root().join("src")) {
        let path = module_path(&file);
        if path == "lib" || path == "main" {
            continue;
        }
        let Some(me) = owner(&layers, &path) else {
            violations.push(format!("{}: not in the layer table", file.display()));
            continue;
        };
        let code = production_code(&read(&file));
        for used in crate_references(&code) {
            let Some(them) = owner(&layers, &used) else {
                continue; // an item of lib.rs itself
            };
            if them.module == me.module {
                continue;
            }
            let inside = me.module.starts_with(&format!("{}::", them.module));
            if them.rank >= me.rank && !inside {
                violations.push(format!(
                    "{} (`{}`, layer {}) uses crate::{used} (`{}`, layer {}): a module may use \
                     only layers below its own",
                    rel(&file),
                    me.module,
                    me.rank,
                    them.module,
                    them.rank
                ));
            }
            if me.kind == Kind::Pure && them.kind == Kind::Edge {
                violations.push(format!(
                    "{} (`{}`, pure) uses crate::{used} (`{}`, an IO edge)",
                    rel(&file),
                    me.module,
                    them.module
                ));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_pure_core_does_no_io_and_reads_no_clock() {
    let layers = layer_table();
    let mut violations = Vec::new();
    for file in rust_files(&repo_root().join("src")) {
        let path = module_path(&file);
        let Some(me) = owner(&layers, &path) else {
            continue; // reported by modules_import_only_the_layers_below_them
        };
        if me.kind != Kind::Pure {
            continue;
        }
        let code = production_code(&read(&file));
        for (n, line) in code.lines().enumerate() {
            for word in IMPURE {
                if contains_word(line, word) {
                    violations.push(format!(
                        "{}:{}: `{word}` in the pure module `{}`: {}",
                        rel(&file),
                        n + 1,
                        me.module,
                        line.trim()
                    ));
                }
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

/// `word` occurs in `line` not as part of a longer identifier.
fn contains_word(line: &str, word: &str) -> bool {
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    line.match_indices(word).any(|(at, _)| {
        let before = line[..at].chars().next_back();
        let after = line[at + word.len()..].chars().next();
        !before.is_some_and(ident) && !after.is_some_and(ident)
    })
}

fn rel(file: &Path) -> String {
    file.strip_prefix(repo_root())
        .unwrap_or(file)
        .display()
        .to_string()
}

/// The documents whose claims about the code are checked.
fn documents() -> Vec<PathBuf> {
    let root = repo_root();
    let mut docs = vec![root.join("README.md"), root.join("ARCHITECTURE.md")];
    let mut more: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("list docs/")
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    more.sort();
    docs.extend(more);
    docs
}

#[test]
fn paths_named_in_the_documents_exist() {
    let root = repo_root();
    let mut missing = Vec::new();
    for doc in documents() {
        for quoted in backticked(&read(&doc)) {
            for word in quoted.split_whitespace() {
                let word = word.trim_end_matches([',', '.', ':', ')']);
                let is_source = [
                    "src/",
                    "tests/",
                    "config/",
                    "systemd/",
                    "firmware-protocols/",
                ]
                .iter()
                .any(|p| word.starts_with(p));
                if !is_source || word.contains(['*', '<', '{', '…']) {
                    continue;
                }
                if !root.join(word).exists() {
                    missing.push(format!("{}: `{word}`", rel(&doc)));
                }
            }
        }
    }
    assert!(
        missing.is_empty(),
        "paths named in the documents that do not exist:\n{}",
        missing.join("\n")
    );
}

#[test]
fn types_named_in_the_documents_exist() {
    let mut defined = BTreeSet::new();
    for file in rust_files(&repo_root().join("src")) {
        let code = read(&file);
        for keyword in ["struct ", "enum ", "trait ", "type "] {
            for (at, _) in code.match_indices(keyword) {
                let name: String = code[at + keyword.len()..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                defined.insert(name);
            }
        }
    }
    let mut missing = Vec::new();
    for doc in documents() {
        for quoted in backticked(&read(&doc)) {
            // `SjjReport`, `knitd::field::GeodesicField`, `Progress::cancelled`: the type part.
            let last_type = quoted
                .split("::")
                .filter(|p| is_type_name(p))
                .last()
                .map(str::to_string);
            let Some(name) = last_type else { continue };
            if quoted.contains(char::is_whitespace) || quoted != quoted.trim() {
                continue;
            }
            if !defined.contains(&name) {
                missing.push(format!("{}: `{quoted}`", rel(&doc)));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "types named in the documents that the source does not define:\n{}",
        missing.join("\n")
    );
}

/// A Rust type name as the docs write one: `CamelCase` with at least one lower-case letter and
/// an inner capital (so `OK`, `README`, `Brother` and `G` do not count).
fn is_type_name(word: &str) -> bool {
    let mut chars = word.chars();
    let Some(first) = chars.next() else {
        return false;
    };
    first.is_ascii_uppercase()
        && word.chars().all(|c| c.is_ascii_alphanumeric())
        && word.chars().any(|c| c.is_ascii_lowercase())
        && word.chars().skip(1).any(|c| c.is_ascii_uppercase())
}

/// The ```toml block under "## Design bundles" of the README.
fn readme_design_block() -> String {
    let readme = read(&repo_root().join("README.md"));
    let block = section(&readme, "Design bundles", "README.md")
        .split("```toml\n")
        .nth(1)
        .and_then(|b| b.split("\n```").next())
        .expect("the section has a ```toml block");
    block.to_string()
}

/// The `key = value` of a commented README line (`# vertices = [0, 5, 9]   # a chain`), if the
/// value is TOML (lines like `# point = [x, y, z]` are prose and are skipped).
fn commented_option(line: &str) -> Option<String> {
    let body = line.trim_start().strip_prefix("# ")?;
    let body = body.split("  ").next().unwrap_or(body);
    let body = body.split(" #").next().unwrap_or(body).trim();
    let (key, _) = body.split_once(" = ")?;
    if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return None;
    }
    body.parse::<toml::Table>().ok().map(|_| body.to_string())
}

knitd_test!(readme_design_format_is_what_the_parser_reads, |dir| {
    use knitd::mesh::shapes::{Hemisphere, Shape};
    let block = readme_design_block();
    let mesh = Shape::Hemisphere(Hemisphere {
        radius_mm: 60.0,
        edge_mm: 6.0,
    })
    .build()
    .expect("hemisphere");
    std::fs::write(dir.join("garment.obj"), knitd::mesh::format_obj(&mesh)).expect("write obj");

    // The block as written (its uncommented lines) is a design that loads.
    std::fs::write(dir.join("design.toml"), &block).expect("write design.toml");
    if let Err(e) = knitd::design::load(dir) {
        panic!("the README's design.toml block does not load: {e}");
    }

    // Each commented option, uncommented in its section, is a key the parser knows: it may be
    // refused for its value or for clashing with the line it is an alternative to, but never
    // as an unknown key.
    let lines: Vec<&str> = block.lines().collect();
    let mut tried = 0;
    for (n, line) in lines.iter().enumerate() {
        let Some(option) = commented_option(line) else {
            continue;
        };
        let mut variant = lines.clone();
        variant[n] = &option;
        std::fs::write(dir.join("design.toml"), variant.join("\n")).expect("write design.toml");
        tried += 1;
        if let Err(e) = knitd::design::load(dir) {
            let message = format!("{e:?}");
            assert!(
                !message.contains("unknown"),
                "README option `{option}` is not a key the design parser knows: {message}"
            );
        }
    }
    assert!(
        tried >= 5,
        "only {tried} commented options found in the README block"
    );
});

/// The options of `config/knitd.toml`, set or shown commented out (`# dir = "/mnt/shima"`), as
/// `section.key` (`[[machine]] key` for the machine tables).
fn service_config_options() -> BTreeSet<String> {
    let text = read(&repo_root().join("config/knitd.toml"));
    let mut section = String::new();
    let mut options = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix("[[").and_then(|l| l.strip_suffix("]]")) {
            section = format!("[[{name}]] ");
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = format!("{name}.");
            continue;
        }
        let option = if line.starts_with('#') {
            commented_option(line)
        } else {
            Some(line.to_string()).filter(|l| l.contains(" = "))
        };
        if let Some((key, _)) = option.as_deref().and_then(|o| o.split_once(" = ")) {
            options.insert(format!("{section}{}", key.trim()));
        }
    }
    options
}

/// The option names of the table in docs/daemon.md's "## Configuration" section.
fn documented_service_options() -> BTreeSet<String> {
    let text = read(&repo_root().join("docs/daemon.md"));
    section(&text, "Configuration", "docs/daemon.md")
        .lines()
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split('`').next())
        .map(str::to_string)
        .collect()
}

#[test]
fn every_service_option_is_in_the_bundled_config_and_the_docs() {
    let bundled = service_config_options();
    let documented = documented_service_options();
    assert!(
        bundled.len() > 20 && bundled.contains("paths.inbox"),
        "config/knitd.toml read wrongly: {bundled:?}"
    );
    let undocumented: Vec<_> = bundled.difference(&documented).collect();
    let not_bundled: Vec<_> = documented.difference(&bundled).collect();
    assert!(
        undocumented.is_empty() && not_bundled.is_empty(),
        "config/knitd.toml and the option table of docs/daemon.md differ:\n  in the config, not \
         documented: {undocumented:?}\n  documented, not in the config: {not_bundled:?}"
    );
    // And the bundled file is what the parser reads: every option known (unknown ones are
    // errors), every value the default it claims to be (checked by the config's unit test).
    let path = repo_root().join("config/knitd.toml");
    knitd::daemon::Config::parse(&read(&path), &path, Path::new("/"))
        .unwrap_or_else(|e| panic!("config/knitd.toml does not parse: {e:?}"));
}
