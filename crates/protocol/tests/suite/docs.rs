//! The documents that name the requests stay true to the code: the README's map, this crate's
//! opening paragraph, the session's lanes and `docs/protocol.md` (its table of requests and its
//! version line against its changelog) all list exactly the variants of `messages::Request`;
//! the CARTA guide names only what the plugin ships.

use std::collections::BTreeSet;
use std::path::Path;

fn read(relative: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The variants of `pub enum Request`, read from its source: what the documents must name.
fn request_variants() -> BTreeSet<String> {
    let source = read("src/messages.rs");
    let body = source
        .split("pub enum Request {")
        .nth(1)
        .and_then(|rest| rest.split("\n}\n").next())
        .expect("messages.rs has `pub enum Request {`");
    let variants: BTreeSet<String> = body
        .lines()
        .filter(|line| line.starts_with("    ") && !line.starts_with("     "))
        .map(str::trim)
        .filter(|line| !line.starts_with("//") && !line.starts_with('#'))
        .filter_map(|line| {
            let name: String = line.chars().take_while(char::is_ascii_alphanumeric).collect();
            name.starts_with(|c: char| c.is_ascii_uppercase()).then_some(name)
        })
        .collect();
    assert!(variants.len() >= 7, "too few variants read from messages.rs: {variants:?}");
    variants
}

fn number_word(n: usize) -> &'static str {
    [
        "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten",
        "eleven",
    ]
    .get(n)
    .copied()
    .expect("a word for the number of requests (extend the list)")
}

/// The capitalised words of `text` that are requests or look like one (CamelCase).
fn names_in(text: &str) -> BTreeSet<String> {
    text.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|word| word.starts_with(|c: char| c.is_ascii_uppercase()) && word.len() > 2)
        .map(String::from)
        .collect()
}

fn joined(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn the_readme_map_names_every_request() {
    let variants = request_variants();
    let readme = joined(&read("../../README.md"));
    let phrase =
        format!("the handlers of the {} requests (handlers/: ", number_word(variants.len()));
    let listed = readme
        .split(&phrase)
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .unwrap_or_else(|| panic!("README.md's Layout has no \"{phrase}…)\""));
    assert_eq!(names_in(listed), variants, "README.md lists {listed:?}");
}

#[test]
fn the_crate_opening_names_every_request() {
    let variants = request_variants();
    let lib = read("src/lib.rs");
    let opening: String = lib
        .lines()
        .take_while(|line| line.starts_with("//!") && line.trim() != "//!")
        .collect::<Vec<_>>()
        .join(" ");
    let opening = joined(&opening.replace("//!", " "));
    let count = format!("{} requests:", number_word(variants.len()));
    assert!(opening.contains(&count), "lib.rs's opening does not say \"{count}\": {opening}");
    for variant in &variants {
        assert!(opening.contains(variant.as_str()), "lib.rs's opening omits {variant}");
    }
}

#[test]
fn the_lanes_docs_place_every_request() {
    let variants = request_variants();
    for file in ["src/session/lanes.rs", "src/session/mod.rs"] {
        let text = joined(&read(file).replace("//!", " "));
        let serial: BTreeSet<String> = variants.iter().filter(|v| *v != "Image").cloned().collect();
        for variant in &serial {
            assert!(text.contains(variant.as_str()), "{file} does not place {variant} on a lane");
        }
    }
}

#[test]
fn the_protocol_document_lists_every_request_and_its_version_is_the_changelogs() {
    let variants = request_variants();
    let document = read("../../docs/protocol.md");
    let table: BTreeSet<String> = document
        .split("### Requests")
        .nth(1)
        .expect("docs/protocol.md has a Requests section")
        .lines()
        .skip_while(|line| !line.starts_with("| type"))
        .skip(2)
        .take_while(|line| line.starts_with('|'))
        .filter_map(|line| line.split('`').nth(1).map(String::from))
        .collect();
    assert_eq!(table, variants, "docs/protocol.md's table of requests");

    let version: u32 = document
        .lines()
        .find_map(|line| line.strip_prefix("Version of this document: "))
        .and_then(|rest| rest.split_whitespace().next()?.parse().ok())
        .expect("docs/protocol.md has \"Version of this document: N\"");
    let changelog = document.split("### Changelog").nth(1).expect("a changelog");
    let newest = changelog
        .lines()
        .filter_map(|line| line.strip_prefix("- ")?.split_whitespace().next()?.parse::<u32>().ok())
        .max()
        .expect("numbered changelog entries");
    assert_eq!(version, newest, "the version line against the changelog's newest entry");
}

/// The CARTA guide is followed literally by a maintainer: every `carta_volume::` name it uses
/// (a type, a function, or one of the CMake targets `plugin` and `headers`) is one the plugin
/// ships, in `cpp/include/carta_volume/` or the bridge (`bridge/src/lib.rs`, by its C++ name).
#[test]
fn the_carta_guide_names_only_what_the_plugin_ships() {
    let guide = read("../../docs/integrating-with-carta.md");
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cpp/include/carta_volume");
    let mut shipped = read("../../bridge/src/lib.rs");
    for entry in std::fs::read_dir(&include).unwrap() {
        shipped += &std::fs::read_to_string(entry.unwrap().path()).unwrap();
    }
    let shipped_names = names_in(&shipped);
    let mut missing = BTreeSet::new();
    for (at, _) in guide.match_indices("carta_volume::") {
        let name: String = guide[at + "carta_volume::".len()..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let cmake_target = name == "plugin" || name == "headers";
        if !name.is_empty() && !cmake_target && !shipped_names.contains(&name) {
            missing.insert(name);
        }
    }
    assert!(missing.is_empty(), "the guide names what the plugin does not ship: {missing:?}");
    // And the headers it tells CARTA to include exist.
    for (at, _) in guide.match_indices("\"carta_volume/") {
        let header: String = guide[at + 1..].chars().take_while(|c| *c != '"').collect();
        assert!(
            include.parent().unwrap().join(&header).exists(),
            "the guide includes {header}, which is not in cpp/include"
        );
    }
}
