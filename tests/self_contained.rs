//! A clone is the whole project: `scripts/check-self-contained` (which the test command runs
//! first) passes on this repository and catches each way a file can point outside it.

use std::path::Path;
use std::process::Command;

fn check(root: Option<&Path>) -> (i32, String) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check-self-contained");
    let mut cmd = Command::new("python3");
    cmd.arg(script);
    if let Some(r) = root {
        cmd.arg("--root").arg(r);
    }
    let out = cmd.output().expect("python3 runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn the_repository_refers_to_nothing_outside_it() {
    let (code, stderr) = check(None);
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn each_kind_of_outside_reference_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("tests")).unwrap();
    std::fs::write(d.join("docs.md"), "[ok](tests/a.rs) and [gone](missing.md)\n").unwrap();
    // Built from parts, so that this file does not itself point outside.
    let climb = ["..", "..", "shared"].join("/");
    let machine = ["", "work", "main"].join("/");
    std::fs::write(d.join("tests/a.rs"), format!("let p = \"{climb}/data/x.bvh\";\nlet q = \"../tests/a.rs\";\n"))
        .unwrap();
    std::fs::write(d.join("b.sh"), format!("cat {machine}/README.md\n")).unwrap();
    let (code, stderr) = check(Some(d));
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("docs.md:1: a link to a file the repository does not have: missing.md"), "{stderr}");
    assert!(stderr.contains(&format!("tests/a.rs:1: points outside the repository: {climb}")), "{stderr}");
    assert!(!stderr.contains("tests/a.rs:2"), "a path that stays inside is fine: {stderr}");
    assert!(stderr.contains("b.sh:1: an absolute path of a development machine"), "{stderr}");
    assert!(stderr.contains("3 reference(s) outside the repository"), "{stderr}");
}
