//! `ghlog export-labels` / `import-labels` end to end: the round trips through each format give
//! back exactly the labels, bad files are errors naming the file and the label, and the real
//! tools read the exports: datumaro reads the CVAT export pixel for pixel, and a real Label
//! Studio server on loopback takes the project, the tasks and an annotation edited through its
//! API, whose export `import-labels` turns back into exactly the masks.
//!
//! The tools live in `.venv-datumaro` and `.venv-labelstudio` (scripts/setup.sh); without them
//! those two tests skip, unless `GHLOG_REQUIRE_INTEROP=1` (CI), where that is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{code, ghlog, labelled, runtime_available, s, stderr, workspace};

/// The selected frames of a generated log: (select directory, its label directory).
fn selected(dir: &Path, n: &str) -> PathBuf {
    let log = labelled(dir, "a", 20, 7);
    let out = dir.join("chosen");
    let o = ghlog(&[
        "select",
        &s(&log),
        "-n",
        n,
        "--min-gap",
        "0.2",
        "-o",
        &s(&out),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    out
}

/// `<log_time_ns>.png` -> pixels, of the select directory's labels.
fn selected_labels(chosen: &Path) -> Vec<(u64, Vec<u8>)> {
    std::fs::read_to_string(chosen.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let img = crate::common::label_png(&chosen.join(v["label"].as_str().unwrap()));
            (v["log_time_ns"].as_u64().unwrap(), img.into_raw())
        })
        .collect()
}

fn imported(dir: &Path, t: u64) -> Vec<u8> {
    crate::common::label_png(&dir.join(format!("{t}.png"))).into_raw()
}

fn run_ok(args: &[&str]) {
    let o = ghlog(args);
    assert_eq!(code(&o), 0, "{args:?}: {}", stderr(&o));
}

#[test]
fn both_formats_round_trip_exactly_and_bad_files_are_named() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let chosen = selected(dir.path(), "4");
    let want = selected_labels(&chosen);
    assert_eq!(want.len(), 4);
    assert!(
        want.iter().any(|(_, px)| px.contains(&255)),
        "no unlabelled pixel to carry"
    );
    for (format, import_from, extra) in [
        ("cvat", "cvat", &[][..]),
        (
            "label-studio",
            "label-studio/tasks.json",
            &["--predictions"][..],
        ),
    ] {
        let export = dir.path().join(format);
        run_ok(&[
            "export-labels",
            &s(&chosen),
            "--format",
            format,
            "-o",
            &s(&export),
        ]);
        let back = dir.path().join(format!("{format}-back"));
        let mut args = vec![
            "import-labels".to_string(),
            s(&dir.path().join(import_from)),
            "--format".into(),
            format.into(),
            "-o".into(),
            s(&back),
        ];
        args.extend(extra.iter().map(|e| e.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run_ok(&args);
        for (t, px) in &want {
            assert_eq!(&imported(&back, *t), px, "{format}: frame {t}");
        }
    }
    // CVAT: the label map names the classes in the palette's colours, background first.
    let cvat = dir.path().join("cvat");
    let labelmap = std::fs::read_to_string(cvat.join("labelmap.txt")).unwrap();
    assert!(
        labelmap.contains("background:0,0,0::\nplant:0,158,115::"),
        "{labelmap}"
    );

    // Bad files: a label the classes lack, a mask of another size, a colour of no label.
    let broken = |name: &str, edit: &dyn Fn(&Path)| -> String {
        let copy = dir.path().join(name);
        copy_dir(&cvat, &copy);
        edit(&copy);
        let o = ghlog(&[
            "import-labels",
            &s(&copy),
            "--format",
            "cvat",
            "-o",
            &s(&dir.path().join(format!("{name}-out"))),
        ]);
        assert_eq!(code(&o), 1, "{name}: {}", stderr(&o));
        assert!(!dir
            .path()
            .join(format!("{name}-out/manifest.jsonl"))
            .exists());
        stderr(&o)
    };
    let err = broken("tree", &|d| {
        let p = d.join("labelmap.txt");
        let t = std::fs::read_to_string(&p)
            .unwrap()
            .replace("\nground:", "\ntree:");
        std::fs::write(p, t).unwrap();
    });
    assert!(
        err.contains("labelmap.txt") && err.contains("`tree`"),
        "{err}"
    );
    let first_mask = |d: &Path| {
        std::fs::read_dir(d.join("SegmentationClass"))
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .min()
            .unwrap()
    };
    let err = broken("size", &|d| {
        image::RgbImage::new(10, 10).save(first_mask(d)).unwrap();
    });
    assert!(
        err.contains("SegmentationClass") && err.contains("10x10"),
        "{err}"
    );
    let err = broken("colour", &|d| {
        let p = first_mask(d);
        let mut img = image::open(&p).unwrap().to_rgb8();
        img.put_pixel(3, 2, image::Rgb([1, 2, 3]));
        img.save(&p).unwrap();
    });
    assert!(err.contains("1,2,3") && err.contains("(3, 2)"), "{err}");

    // Label Studio: a label the classes lack and a broken mask name the task and the label.
    let tasks = dir.path().join("label-studio/tasks.json");
    let text = std::fs::read_to_string(&tasks).unwrap();
    for (name, bad, needle) in [
        (
            "ls-tree",
            text.replacen("\"ground\"", "\"tree\"", 1),
            "`tree`",
        ),
        (
            "ls-rle",
            text.replacen("\"rle\":[0,", "\"rle\":[255,", 1),
            "RLE",
        ),
    ] {
        let p = dir.path().join(format!("{name}.json"));
        std::fs::write(&p, bad).unwrap();
        let o = ghlog(&[
            "import-labels",
            &s(&p),
            "--format",
            "label-studio",
            "--predictions",
            "-o",
            &s(&dir.path().join(name)),
        ]);
        let err = stderr(&o);
        assert_eq!(code(&o), 1, "{name}: {err}");
        assert!(
            err.contains(&format!("{name}.json")) && err.contains("task") && err.contains(needle),
            "{name}: {err}"
        );
    }
    // Without `--predictions` nothing was annotated: every task is skipped, said so (exit 3).
    let o = ghlog(&[
        "import-labels",
        &s(&tasks),
        "--format",
        "label-studio",
        "-o",
        &s(&dir.path().join("none")),
    ]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("4 frames have no mask"),
        "{}",
        stderr(&o)
    );
}

fn copy_dir(from: &Path, to: &Path) {
    for f in crate::common::walk(from) {
        let dest = to.join(f.strip_prefix(from).unwrap());
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::copy(&f, dest).unwrap();
    }
}

fn driver(python: &Path, args: &[&str]) -> serde_json::Value {
    let o = Command::new(python)
        .arg(workspace().join("tests/interop/annotation_tools.py"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let out = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(out.lines().last().unwrap()).unwrap()
}

#[test]
fn datumaro_reads_the_cvat_export_pixel_for_pixel() {
    if !runtime_available() {
        return;
    }
    let Some(python) = crate::common::tool_python(".venv-datumaro", "datumaro") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let chosen = selected(dir.path(), "3");
    let cvat = dir.path().join("cvat");
    run_ok(&[
        "export-labels",
        &s(&chosen),
        "--format",
        "cvat",
        "-o",
        &s(&cvat),
    ]);
    let v = driver(
        &python,
        &["check-cvat", &s(&cvat), &s(&chosen.join("labels"))],
    );
    assert_eq!(v["items"], 3, "{v}");
    assert_eq!(v["pixels"], 3 * 96 * 72, "{v}");
    assert_eq!(
        v["labels"],
        serde_json::json!(["background", "plant", "artificial_object", "ground"])
    );
}

#[test]
fn a_real_label_studio_server_round_trips_an_edited_annotation() {
    if !runtime_available() {
        return;
    }
    let Some(python) = crate::common::tool_python(".venv-labelstudio", "label_studio") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let chosen = selected(dir.path(), "3");
    let ls = dir.path().join("to-label");
    run_ok(&[
        "export-labels",
        &s(&chosen),
        "--format",
        "label-studio",
        "-o",
        &s(&ls),
    ]);
    let work = dir.path().join("ls-work");
    let v = driver(&python, &["label-studio-round-trip", &s(&ls), &s(&work)]);
    assert_eq!(v["tasks"], 3, "{v}");
    let back = dir.path().join("hand-labels");
    run_ok(&[
        "import-labels",
        &s(&work.join("export.json")),
        "--format",
        "label-studio",
        "-o",
        &s(&back),
    ]);
    let pseudo = selected_labels(&chosen);
    let mut edited = 0;
    for (t, px) in &pseudo {
        let expected = imported(&work.join("expected"), *t);
        let got = imported(&back, *t);
        assert_eq!(
            got, expected,
            "frame {t}: import-labels differs from Label Studio's masks"
        );
        edited += usize::from(&got != px);
    }
    assert_eq!(
        edited, 1,
        "exactly the edited frame differs from its pseudo-label"
    );
    // The hand labels are what `ghlog score --gt` reads.
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&back),
        "--pred",
        &format!("pseudo={}", s(&chosen.join("manifest.jsonl"))),
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["predictions"][0]["counts"]["frames"], 3);
}

/// `-o` relative to the current folder: the Label Studio hint names the folder the images are
/// served from, not an empty path.
#[test]
fn the_label_studio_hint_names_the_folder_of_a_relative_output() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let chosen = selected(dir.path(), "2");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .current_dir(dir.path())
        .args([
            "export-labels",
            &s(&chosen),
            "--format",
            "label-studio",
            "-o",
            "ls",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(0), "{err}");
    let root = std::path::absolute(dir.path()).unwrap();
    assert!(
        err.contains(&format!("images served from `{}`", root.display())),
        "{err}"
    );
}
