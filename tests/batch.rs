//! Batch solve end to end: the real binary over several captures and folders. Each input's
//! folder holds what a single solve writes, byte for byte; a failing input stops nothing
//! else; re-runs skip what is up to date; the summary lists every input.

mod common;

use common::{files, kinsynth};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Writes a generated pose file of `frames` frames (seed `seed`) to `dir/name`.
fn generated(dir: &Path, name: &str, frames: usize, seed: u64) {
    let r = kinsynth(
        dir,
        &[
            "generate",
            "--out",
            name,
            "--frames",
            &frames.to_string(),
            "--seed",
            &seed.to_string(),
            "--noise-mm",
            "1",
            "--noise-deg",
            "0.5",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
}

fn summary(out: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("a summary")).expect("JSON")
}

/// `(name, status)` of every clip in the summary, in order.
fn statuses(out: &Path) -> Vec<(String, String)> {
    summary(out)["clips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["name"].as_str().unwrap().to_owned(), c["status"].as_str().unwrap().to_owned()))
        .collect()
}

/// A BVH of the shipped test data, copied into `dir`.
fn bvh_into(dir: &Path, name: &str) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh/cmu_deepmotion_example.bvh");
    let to = dir.join(name);
    std::fs::copy(src, &to).unwrap();
    to
}

#[test]
fn a_batch_writes_what_single_solves_write_with_unique_names() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("lib/a")).unwrap();
    std::fs::create_dir_all(d.join("lib/b")).unwrap();
    generated(&d.join("lib/a"), "walk.json", 120, 1);
    generated(&d.join("lib/a"), "run.json", 90, 2);
    generated(&d.join("lib/b"), "walk.json", 80, 3);
    bvh_into(&d.join("lib/b"), "cmu.bvh");
    // Not a pose file: a folder's other JSON files are left out.
    std::fs::write(d.join("lib/a/map.json"), "{\"pelvis\": \"Hips\"}").unwrap();
    let r = kinsynth(d, &["solve", "lib/a", "lib/b", "--out-dir", "out", "--jobs", "2"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(
        statuses(&d.join("out")),
        [("run", "ok"), ("walk", "ok"), ("cmu", "ok"), ("walk-2", "ok")].map(|(a, b)| (a.to_owned(), b.to_owned()))
    );
    let s = summary(&d.join("out"));
    assert_eq!((s["inputs"].as_u64(), s["failed"].as_u64()), (Some(4), Some(0)));
    let walk2 = &s["clips"][3];
    assert_eq!(walk2["input"], "lib/b/walk.json");
    assert_eq!(walk2["frames"], 80);
    assert_eq!(walk2["joints"], 13);
    assert!(walk2["position_rms_m"].as_f64().unwrap() > 0.0 && walk2["position_rms_m"].as_f64().unwrap() < 0.01);
    assert!(walk2["seconds"].as_f64().unwrap() > 0.0);
    assert_eq!(walk2["outputs"]["glb"], "walk-2/animation.glb");
    let csv = std::fs::read_to_string(d.join("out/summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv.lines().nth(4).unwrap().starts_with("lib/b/walk.json,walk-2,ok,,80,13,"), "{csv}");

    // Each clip's folder holds exactly what `solve INPUT --out-dir` writes, plus its record.
    for (input, name) in [("lib/a/walk.json", "walk"), ("lib/b/walk.json", "walk-2"), ("lib/b/cmu.bvh", "cmu")] {
        let single = d.join("single").join(name);
        let r = kinsynth(d, &["solve", input, "--out-dir", single.to_str().unwrap(), "--quiet"]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let batch = d.join("out").join(name);
        let mut names = files(&batch);
        names.retain(|p| p != Path::new("job.json"));
        assert_eq!(names, files(&single), "{name}");
        for f in names {
            assert!(std::fs::read(batch.join(&f)).unwrap() == std::fs::read(single.join(&f)).unwrap(), "{name}/{f:?}");
        }
    }
}

#[test]
fn a_corrupt_input_and_an_unwritable_output_fail_alone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("in")).unwrap();
    for (k, name) in ["c1.json", "c2.json", "c3.json", "c4.json"].iter().enumerate() {
        generated(&d.join("in"), name, 60 + 20 * k, k as u64 + 1);
    }
    // A corrupt capture: a pose file cut short.
    let whole = std::fs::read(d.join("in/c2.json")).unwrap();
    std::fs::write(d.join("in/c2.json"), &whole[..whole.len() / 2]).unwrap();
    // An output that cannot be written: a folder (with a file in it) where c3's glTF goes.
    std::fs::create_dir_all(d.join("out/c3/animation.glb/inside")).unwrap();
    let r = kinsynth(d, &["solve", "in", "--out-dir", "out"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.lines().last().unwrap().contains("2 of 4 failed"), "{}", r.stderr);
    assert!(r.stderr.contains("c2.json") && r.stderr.contains("c3/animation.glb"), "{}", r.stderr);
    assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    let s = summary(&d.join("out"));
    let clips = s["clips"].as_array().unwrap();
    let status: Vec<&str> = clips.iter().map(|c| c["status"].as_str().unwrap()).collect();
    assert_eq!(status, ["ok", "failed", "failed", "ok"]);
    assert!(clips[1]["error"].as_str().unwrap().contains("in/c2.json"), "{}", clips[1]["error"]);
    assert!(clips[2]["error"].as_str().unwrap().contains("animation.glb"), "{}", clips[2]["error"]);
    assert_eq!(s["failed"], 2);
    // The others are complete; nothing of the failed ones is left but what was there before.
    for ok in ["c1", "c4"] {
        assert_eq!(
            files(&d.join("out").join(ok)),
            ["animation.bvh", "animation.glb", "fit.svg", "job.json", "skeleton.json"].map(PathBuf::from)
        );
    }
    // A failed clip's folder holds its record alone, which says why.
    assert_eq!(files(&d.join("out/c2")), [PathBuf::from("job.json")]);
    let record: Value = serde_json::from_slice(&std::fs::read(d.join("out/c2/job.json")).unwrap()).unwrap();
    assert_eq!((record["status"].as_str(), &record["error"]), (Some("failed"), &clips[1]["error"]));
    assert_eq!(files(&d.join("out/c3")), [PathBuf::from("job.json")]);
    assert!(d.join("out/c3/animation.glb/inside").is_dir());
}

#[test]
fn re_runs_skip_what_is_up_to_date_and_redo_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("in")).unwrap();
    for (k, name) in ["a.json", "b.json", "c.json"].iter().enumerate() {
        generated(&d.join("in"), name, 50, k as u64 + 1);
    }
    let run = |extra: &[&str]| {
        let mut args = vec!["solve", "in", "--out-dir", "out"];
        args.extend_from_slice(extra);
        let r = kinsynth(d, &args);
        assert_eq!(r.code, 0, "{}", r.stderr);
        statuses(&d.join("out")).into_iter().map(|(_, s)| s).collect::<Vec<_>>()
    };
    assert_eq!(run(&[]), ["ok", "ok", "ok"]);
    let first = std::fs::read(d.join("out/b/skeleton.json")).unwrap();
    assert_eq!(run(&[]), ["skipped", "skipped", "skipped"]);
    // A batch killed while writing b: its record is the last thing written, so b is redone.
    std::fs::remove_file(d.join("out/b/job.json")).unwrap();
    assert_eq!(run(&[]), ["skipped", "ok", "skipped"]);
    assert!(std::fs::read(d.join("out/b/skeleton.json")).unwrap() == first);
    // An input newer than its outputs.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let c = std::fs::read(d.join("in/c.json")).unwrap();
    std::fs::write(d.join("in/c.json"), c).unwrap();
    assert_eq!(run(&[]), ["skipped", "skipped", "ok"]);
    // Other options, then --force.
    assert_eq!(run(&["--reference-frame", "3"]), ["ok", "ok", "ok"]);
    assert_eq!(run(&["--reference-frame", "3"]), ["skipped", "skipped", "skipped"]);
    assert_eq!(run(&["--reference-frame", "3", "--force"]), ["ok", "ok", "ok"]);
}

#[test]
fn per_clip_jobs_merged_by_summarize_equal_the_batch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("in")).unwrap();
    generated(&d.join("in"), "x.json", 70, 4);
    generated(&d.join("in"), "y.json", 40, 5);
    std::fs::write(d.join("in/z.json"), "{\"format\": \"kinsynth-poses\", \"version\": 1").unwrap();
    let r = kinsynth(d, &["solve", "in", "--out-dir", "batch", "--jobs", "1"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    for name in ["x", "y", "z"] {
        let input = format!("in/{name}.json");
        let r = kinsynth(d, &["solve", &input, "--batch", "--name", name, "--no-summary", "--out-dir", "jobs"]);
        assert_eq!(r.code, 0, "{name}: {}", r.stderr);
        assert!(!d.join("jobs/summary.json").exists());
    }
    let r = kinsynth(d, &["summarize", "--out-dir", "jobs", "x/job.json", "y/job.json", "z/job.json"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("1 of 3 failed"), "{}", r.stderr);
    // The same files, the same bytes, but for the timings.
    assert_eq!(files(&d.join("jobs")), files(&d.join("batch")));
    let without_seconds = |p: PathBuf| {
        let text = std::fs::read_to_string(p).unwrap();
        text.lines().filter(|l| !l.trim_start().starts_with("\"seconds\"")).collect::<Vec<_>>().join("\n")
    };
    for f in files(&d.join("batch")) {
        let name = f.to_string_lossy().into_owned();
        if name.ends_with("job.json") || name == "summary.json" {
            assert_eq!(without_seconds(d.join("batch").join(&f)), without_seconds(d.join("jobs").join(&f)), "{name}");
        } else if name != "summary.csv" {
            assert!(
                std::fs::read(d.join("batch").join(&f)).unwrap() == std::fs::read(d.join("jobs").join(&f)).unwrap()
            );
        }
    }
}
