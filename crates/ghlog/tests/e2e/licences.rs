//! Every crate of the lock file is under a licence that ghlog's MIT licence can ship with
//! (THIRD-PARTY.md): a new dependency under another licence, or under none, fails here.

use std::process::Command;

/// The licences a dependency may carry (one of them is enough where it offers a choice).
const ALLOWED: &[&str] = &[
    "MIT",
    "MIT-0",
    "Apache-2.0",
    "Apache-2.0 WITH LLVM-exception",
    "BSD-2-Clause",
    "BSD-3-Clause",
    "0BSD",
    "ISC",
    "Zlib",
    "Unicode-3.0",
    "Unicode-DFS-2016",
    "BSL-1.0",
    "CC0-1.0",
    "Unlicense",
    "WTFPL",
    // libbz2-rs-sys (ROS 1 bags' bz2 chunks): bzip2's own BSD-style licence.
    "bzip2-1.0.6",
];

/// Whether an SPDX expression (`A OR B`, `A AND B`, `(A OR B) AND C`, the old `A/B`) can be
/// met with allowed licences.
fn allowed(expr: &str) -> bool {
    let expr = expr.replace('/', " OR ");
    // `AND` binds tighter than `OR`: some alternative must have all of its parts allowed.
    split_top(&expr, " OR ").iter().any(|alt| {
        split_top(alt, " AND ").iter().all(|part| {
            let part = part.trim();
            match part.strip_prefix('(').and_then(|p| p.strip_suffix(')')) {
                Some(inner) => allowed(inner),
                None => ALLOWED.contains(&part),
            }
        })
    })
}

/// `s` split at `sep` outside parentheses.
fn split_top(s: &str, sep: &str) -> Vec<String> {
    let (mut out, mut depth, mut start) = (Vec::new(), 0i32, 0usize);
    let bytes = s.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'(' => depth += 1,
            b')' => depth -= 1,
            _ if depth == 0 && s[i..].starts_with(sep) => {
                out.push(s[start..i].to_string());
                i += sep.len();
                start = i;
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    out.push(s[start..].to_string());
    out
}

#[test]
fn every_dependency_has_a_licence_ghlog_can_ship_with() {
    assert!(allowed("MIT OR Apache-2.0"));
    assert!(allowed("(MIT OR Apache-2.0) AND Unicode-3.0"));
    assert!(allowed("MIT/Apache-2.0"));
    assert!(!allowed("GPL-3.0-only"));
    assert!(!allowed("MIT AND GPL-3.0-only"));
    assert!(allowed("MIT OR Apache-2.0 OR LGPL-2.1-or-later"));
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--offline", "--locked"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let packages = meta["packages"].as_array().unwrap();
    assert!(packages.len() > 100, "{} packages", packages.len());
    let refused: Vec<String> = packages
        .iter()
        .filter_map(|p| {
            let name = p["name"].as_str().unwrap_or("?");
            match p["license"].as_str() {
                Some(l) if allowed(l) => None,
                Some(l) => Some(format!("{name}: {l}")),
                None => Some(format!("{name}: no licence field")),
            }
        })
        .collect();
    assert!(
        refused.is_empty(),
        "crates under a licence outside THIRD-PARTY.md's list: {refused:?}"
    );
    // ghlog's own crates are MIT, as LICENSE says.
    for p in packages.iter().filter(|p| p["source"].is_null()) {
        assert_eq!(p["license"].as_str(), Some("MIT"), "{}", p["name"]);
    }
}
