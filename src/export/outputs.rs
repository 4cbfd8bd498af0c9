//! Which output paths a run may write, decided before anything is read: an output never
//! replaces an input, another output of the same run, a device, a FIFO, a directory or a
//! read-only file. `-` is standard output, for a run that writes one file.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The path that means standard output.
pub const STDOUT: &str = "-";

/// Whether `path` is `-` (standard output).
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == STDOUT
}

/// What identifies a file: its device and inode when it exists (its canonical path off
/// Unix), else its absolute path.
#[derive(Debug, PartialEq, Eq)]
enum Identity {
    #[cfg_attr(not(unix), allow(dead_code))]
    Inode(u64, u64),
    Path(PathBuf),
}

fn identity(path: &Path) -> Identity {
    #[cfg(unix)]
    if let Ok(m) = std::fs::metadata(path) {
        use std::os::unix::fs::MetadataExt;
        return Identity::Inode(m.dev(), m.ino());
    }
    #[cfg(not(unix))]
    if let Ok(p) = std::fs::canonicalize(path) {
        return Identity::Path(p);
    }
    let absolute = std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_owned());
    let parent = absolute.parent().and_then(|p| std::fs::canonicalize(p).ok());
    match (parent, absolute.file_name()) {
        (Some(p), Some(name)) => Identity::Path(p.join(name)),
        _ => Identity::Path(absolute),
    }
}

/// Checks the outputs of one run (`(option, path)`, e.g. `("--report", "r.json")`) against
/// each other and against its input files; every problem is a usage error (exit status 2).
pub fn check(inputs: &[&Path], outputs: &[(&str, &Path)]) -> Result<()> {
    let usage = |m: String| Err(Error::Usage(m));
    if let Some((flag, _)) = outputs.iter().find(|(_, p)| is_stdout(p)) {
        if outputs.len() > 1 {
            let others: Vec<&str> = outputs.iter().map(|(f, _)| *f).filter(|f| f != flag).collect();
            return usage(format!(
                "{flag} - writes to standard output, which takes one file only; {} also asked for one",
                others.join(", ")
            ));
        }
        return Ok(());
    }
    let ids: Vec<Identity> = outputs.iter().map(|(_, p)| identity(p)).collect();
    for (i, (flag, path)) in outputs.iter().enumerate() {
        if let Some(j) = ids[..i].iter().position(|id| *id == ids[i]) {
            return usage(format!(
                "{} and {flag} would both write {}: give each output its own file",
                outputs[j].0,
                path.display()
            ));
        }
        if let Some(input) = inputs.iter().find(|input| input.exists() && identity(input) == ids[i]) {
            return usage(format!(
                "{flag} {} is the input {}: writing it would destroy the input",
                path.display(),
                input.display()
            ));
        }
        let Ok(meta) = std::fs::metadata(path) else { continue };
        if !meta.is_file() {
            let kind = if meta.is_dir() { "a directory" } else { "not a regular file (a device, FIFO or socket)" };
            return usage(format!("{flag} {} is {kind}; kinsynth writes regular files only", path.display()));
        }
        let writable = !meta.permissions().readonly() && std::fs::OpenOptions::new().append(true).open(path).is_ok();
        if !writable {
            return usage(format!("{flag} {} is read-only; kinsynth will not replace it", path.display()));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn usage(r: Result<()>) -> String {
        match r {
            Err(Error::Usage(m)) => m,
            other => panic!("expected a usage error, got {other:?}"),
        }
    }

    #[test]
    fn an_input_another_output_or_a_device_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.json");
        std::fs::write(&input, "{}").unwrap();
        let r = dir.path().join("r.json");
        assert!(check(&[&input], &[("--report", &r), ("--glb", &dir.path().join("a.glb"))]).is_ok());
        let m = usage(check(&[&input], &[("--report", &input)]));
        assert!(m.contains("destroy the input"), "{m}");
        // The same file under another spelling is still the input.
        let other = dir.path().join(".").join("in.json");
        assert!(usage(check(&[&input], &[("--report", &other)])).contains("input"));
        let m = usage(check(&[&input], &[("--report", &r), ("--glb", &r)]));
        assert!(m.contains("--report and --glb"), "{m}");
        let m = usage(check(&[], &[("--report", Path::new("/dev/null"))]));
        assert!(m.contains("not a regular file"), "{m}");
        let m = usage(check(&[], &[("--report", dir.path())]));
        assert!(m.contains("directory"), "{m}");
        let ro = dir.path().join("ro.json");
        std::fs::write(&ro, "{}").unwrap();
        let mut p = std::fs::metadata(&ro).unwrap().permissions();
        p.set_readonly(true);
        std::fs::set_permissions(&ro, p).unwrap();
        assert!(usage(check(&[], &[("--report", &ro)])).contains("read-only"));
        assert!(check(&[], &[("--report", Path::new("-"))]).is_ok());
        let m = usage(check(&[], &[("--report", Path::new("-")), ("--glb", &r)]));
        assert!(m.contains("standard output"), "{m}");
    }
}
