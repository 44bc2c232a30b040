//! `ghlog score` end to end: figures agree with an independent numpy scorer to 1e-9, MCAP label
//! topics score like the same labels as PNGs, unmatched frames are listed, size mismatches are
//! resized with a warning or refused under `--strict`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ghlog_mcap::image_msg::{
    encode_image, Family, ImageKind, ImageMessage, ImagePayload, RawImage, Stamp,
};
use image::GrayImage;

fn ghlog(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .output()
        .unwrap()
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn python() -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = std::env::var_os("GHLOG_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([workspace().join(".venv/bin/python")])
        .collect();
    candidates.into_iter().find(|p| {
        Command::new(p)
            .args(["-c", "import numpy, PIL"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

fn write_label(dir: &Path, t: u64, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    std::fs::create_dir_all(dir).unwrap();
    GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]))
        .save(dir.join(format!("{t}.png")))
        .unwrap();
}

fn json_of(o: &Output) -> serde_json::Value {
    assert!(
        matches!(o.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn figures_agree_with_an_independent_numpy_scorer() {
    let Some(py) = python() else {
        assert!(
            std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
            "no Python with numpy and Pillow"
        );
        eprintln!("SKIPPED figures_agree_with_an_independent_numpy_scorer: no Python with numpy and Pillow");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(&py)
        .arg(workspace().join("tests/interop/score_numpy.py"))
        .arg("write")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("expected.json")).unwrap())
            .unwrap();
    let gt = dir.path().join("gt");
    let pred = format!("noisy={}", dir.path().join("pred").display());
    let got = json_of(&ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &pred,
        "--json",
    ]));
    let p = &got["predictions"][0];
    let classes = ["plant", "artificial_object", "ground"];
    let close = |a: &serde_json::Value, b: &serde_json::Value, what: &str| {
        let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
        assert!((a - b).abs() <= 1e-9, "{what}: ghlog {a} numpy {b}");
    };
    for (i, c) in classes.iter().enumerate() {
        close(&p["iou"][c], &want["iou"][i], c);
        close(&p["labelled"]["iou"][c], &want["labelled_iou"][i], c);
    }
    close(&p["miou"], &want["miou"], "miou");
    close(
        &p["pixel_accuracy"],
        &want["pixel_accuracy"],
        "pixel_accuracy",
    );
    close(&p["coverage"], &want["coverage"], "coverage");
    close(
        &p["labelled"]["miou"],
        &want["labelled_miou"],
        "labelled miou",
    );
    assert_eq!(p["confusion"]["matrix"], want["matrix"]);
    assert_eq!(p["counts"]["frames"], 12);
}

#[test]
fn hand_made_frames_give_hand_computed_figures_and_a_table() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    // 4x1 frames: truth 0 0 1 2, prediction 0 1 1 255.
    write_label(&gt, 10, 4, 1, |x, _| [0, 0, 1, 2][x as usize]);
    write_label(&pred, 10, 4, 1, |x, _| [0, 1, 1, 255][x as usize]);
    let args = ["score", "--gt", gt.to_str().unwrap(), "--pred"];
    let p = format!("a={}", pred.display());
    let v = json_of(&ghlog(&[&args[..], &[p.as_str(), "--json"]].concat()));
    let x = &v["predictions"][0];
    assert_eq!(x["iou"]["plant"], 0.5);
    assert_eq!(x["iou"]["artificial_object"], 0.5);
    assert_eq!(x["iou"]["ground"], 0.0);
    assert_eq!(x["coverage"], 0.75);
    assert_eq!(x["labelled"]["iou"]["ground"], serde_json::Value::Null);
    let o = ghlog(&[&args[..], &[p.as_str()]].concat());
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("plant") && table.contains("50.0") && table.contains("75.0"),
        "{table}"
    );
    // --plot: a PNG (the figure's content is checked in ghlog-score's plot tests).
    let plot = dir.path().join("plot.png");
    let o = ghlog(&[&args[..], &[p.as_str(), "--plot", plot.to_str().unwrap()]].concat());
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let img = image::open(&plot).unwrap().to_rgb8();
    assert!(img.width() > 200 && img.height() > 200);
    assert!(!dir.path().join("plot.png.tmp").exists());
}

/// `--per-frame`: each frame's figures in the shape of the whole prediction's (IoU as
/// fractions keyed by class name, the same keys), and a single frame's equal the whole.
#[test]
fn per_frame_figures_have_the_shape_of_the_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    write_label(&gt, 10, 4, 1, |x, _| [0, 0, 1, 2][x as usize]);
    write_label(&pred, 10, 4, 1, |x, _| [0, 1, 1, 255][x as usize]);
    write_label(&gt, 20, 4, 1, |_, _| 0);
    write_label(&pred, 20, 4, 1, |_, _| 0);
    let p = format!("a={}", pred.display());
    let v = json_of(&ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &p,
        "--json",
        "--per-frame",
    ]));
    let x = &v["predictions"][0];
    let frames = x["per_frame"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    let f = &frames[0];
    assert_eq!(f["log_time_ns"], 10);
    assert_eq!(f["iou"]["plant"], 0.5);
    assert_eq!(f["iou"]["artificial_object"], 0.5);
    assert_eq!(f["coverage"], 0.75);
    assert_eq!(frames[1]["iou"]["plant"], 1.0);
    assert_eq!(frames[1]["counts"]["scored_pixels"], 4);
    for key in ["iou", "miou", "pixel_accuracy", "coverage", "labelled"] {
        assert!(f.get(key).is_some(), "per-frame `{key}` missing: {f}");
    }
    let keys =
        |o: &serde_json::Value| -> Vec<String> { o.as_object().unwrap().keys().cloned().collect() };
    assert_eq!(keys(&f["iou"]), keys(&x["iou"]));
    assert_eq!(keys(&f["labelled"]), keys(&x["labelled"]));
}

#[test]
fn unmatched_frames_are_listed_and_sizes_resized_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    write_label(&gt, 1, 8, 4, |x, _| (x / 4) as u8);
    write_label(&gt, 2, 8, 4, |_, _| 0);
    write_label(&pred, 1, 4, 2, |x, _| (x / 2) as u8); // half size, same layout
    write_label(&pred, 3, 8, 4, |_, _| 0);
    let p = format!("small={}", pred.display());
    let o = ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &p,
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "note: `small`: 1 prediction frames have no label (scored on the 1 labelled ones): 3"
        ),
        "{err}"
    );
    assert!(err.contains("1 labels have no prediction: 2"), "{err}");
    assert!(err.contains("resized"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["predictions"][0]["iou"]["plant"], 1.0);
    assert_eq!(v["predictions"][0]["iou"]["artificial_object"], 1.0);
    // Sparse hand labels alone (a prediction of every frame, labels of a few) are no warning.
    let full = dir.path().join("full");
    for t in [1, 2, 3] {
        write_label(&full, t, 8, 4, |_, _| 0);
    }
    let sparse = dir.path().join("sparse");
    write_label(&sparse, 2, 8, 4, |_, _| 0);
    let o = ghlog(&[
        "score",
        "--gt",
        sparse.to_str().unwrap(),
        "--pred",
        &format!("full={}", full.display()),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("note: `full`: 2 prediction frames have no label"),
        "{err}"
    );
    let o = ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &p,
        "--strict",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is 4x2 but the label is 8x4"));
    // No frame in common.
    let other = dir.path().join("other");
    write_label(&other, 99, 8, 4, |_, _| 0);
    let o = ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &format!("x={}", other.display()),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shares no log time"));
    // Usage errors.
    let o = ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn an_mcap_label_topic_scores_like_the_same_labels_as_pngs() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pngs) = (dir.path().join("gt"), dir.path().join("pngs"));
    let log = dir.path().join("labels.mcap");
    let schema = ghlog_mcap::schemas::image_schema(Family::Ros2, ImageKind::Raw);
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&log).unwrap(),
    ))
    .unwrap();
    let sid = w
        .add_schema(schema.name, schema.encoding, &schema.data)
        .unwrap();
    let ch = w
        .add_channel(sid, "/camera/pseudolabel", "cdr", &Default::default())
        .unwrap();
    for i in 0..5u64 {
        let t = 1_000 + i;
        let truth = move |x: u32, y: u32| ((x + y + i as u32) % 4) as u8; // 3 = other: not scored
        let guess = move |x: u32, y: u32| {
            if (x * y).is_multiple_of(5) {
                255
            } else {
                ((x + i as u32) % 3) as u8
            }
        };
        write_label(&gt, t, 10, 6, truth);
        write_label(&pngs, t, 10, 6, guess);
        let data: Vec<u8> = (0..6)
            .flat_map(|y| (0..10).map(move |x| guess(x, y)))
            .collect();
        let msg = ImageMessage {
            stamp: Stamp::from_nanos(t),
            frame_id: "camera".into(),
            payload: ImagePayload::Raw(RawImage {
                width: 10,
                height: 6,
                encoding: "mono8".into(),
                is_bigendian: false,
                step: 10,
                data: data.into(),
            }),
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: t,
                publish_time: t,
            },
            &encode_image(Family::Ros2, &msg),
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let topic = format!("log={}:/camera/pseudolabel", log.display());
    let dir_pred = format!("pngs={}", pngs.display());
    let v = json_of(&ghlog(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        &topic,
        "--pred",
        &dir_pred,
        "--json",
    ]));
    let (a, b) = (&v["predictions"][0], &v["predictions"][1]);
    assert_eq!(a["counts"]["frames"], 5);
    assert_eq!(a["confusion"], b["confusion"]);
    assert_eq!(a["iou"], b["iou"]);
    assert!(a["coverage"].as_f64().unwrap() < 1.0);
}

#[test]
fn shared_camvid_labels_are_read() {
    let labels = workspace().join("../shared/data/mcap/labels");
    if !labels.exists() {
        eprintln!(
            "SKIPPED shared_camvid_labels_are_read: {} not found",
            labels.display()
        );
        return;
    }
    // The labels scored against themselves must be perfect, with every class present.
    let p = format!("self={}", labels.display());
    let v = json_of(&ghlog(&[
        "score",
        "--gt",
        labels.to_str().unwrap(),
        "--pred",
        &p,
        "--json",
    ]));
    let x = &v["predictions"][0];
    assert_eq!(x["counts"]["frames"], 60);
    assert_eq!(x["miou"], 1.0);
    assert!(x["counts"]["scored_pixels"].as_u64().unwrap() > 60 * 480 * 360 / 2);
}
