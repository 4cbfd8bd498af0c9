//! Batch solve: many captures (files, and folders of them) in one run, on every core.
//!
//! Each input is solved into its own folder `OUT/NAME/` (`skeleton.json`, `animation.glb`,
//! `animation.bvh`, `fit.svg`) exactly as a single `solve --out-dir OUT/NAME` would, and gets a job
//! record `OUT/NAME/job.json`: the input, the status, the error line, frames, joints, fit,
//! warnings, seconds, the outputs and a fingerprint of the options that made them. The record
//! is written last, so a clip with a record whose fingerprint matches is complete: a re-run
//! (or a killed batch run again) skips it while its outputs are newer than its input. A
//! failed clip's folder holds only its record, with the error; a re-run tries it again.
//! `OUT/summary.json` and `OUT/summary.csv` merge the records; a cluster engine that runs one
//! clip per job (`solve INPUT --batch --name NAME --no-summary`) merges them with
//! [`summarize`] and gets the same files.

use crate::cli::SolveArgs;
use crate::error::{Error, Result};
use crate::export::Staged;
use crate::input::InputKind;
use crate::progress::Progress;
use crate::run::{SolveOutputs, solve_file};
use crate::summary::Summary;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

/// The job record's file name inside a clip's folder.
pub const RECORD: &str = "job.json";

/// Whether `solve` runs as a batch: several inputs, a folder, or `--batch`.
pub fn is_batch(a: &SolveArgs) -> bool {
    a.batch || a.plan || !a.more.is_empty() || a.input.is_dir()
}

/// What became of one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Solved and written in this run.
    Ok,
    /// Its outputs were up to date (newer than the input, made with the same options).
    Skipped,
    /// Not solved: `error` says why; nothing of it was written.
    Failed,
}

/// One input of a batch: its job record and its line in the summary.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipRecord {
    /// The input file as it was named.
    pub input: String,
    /// Its folder in the output folder.
    pub name: String,
    pub status: Status,
    /// The error line of a failed input.
    pub error: Option<String>,
    pub frames: Option<usize>,
    pub joints: Option<usize>,
    /// The fit's position RMS over all segments and frames, in metres.
    pub position_rms_m: Option<f64>,
    /// The fit's orientation RMS, in degrees.
    pub orientation_rms_deg: Option<f64>,
    pub warnings: Vec<String>,
    /// Wall-clock time of reading, solving and writing, in seconds.
    pub seconds: f64,
    /// The files written, relative to the output folder: `report`, `glb`, `bvh`, `plot`.
    pub outputs: BTreeMap<String, String>,
    /// A fingerprint of kinsynth's version and every option that shapes the outputs.
    pub options: String,
}

/// The whole batch, as `summary.json` holds it.
#[derive(Debug, Serialize)]
struct BatchSummary<'a> {
    format: &'static str,
    version: u32,
    inputs: usize,
    failed: usize,
    skipped: usize,
    clips: &'a [ClipRecord],
}

/// One input and the folder it goes to.
struct Job {
    input: PathBuf,
    name: String,
}

/// Runs the batch that `a` describes; `Ok` when every input was solved or up to date.
pub fn run(a: &SolveArgs, quiet: bool) -> Result<String> {
    if a.report.is_some() || a.glb.is_some() || a.gltf.is_some() || a.bvh.is_some() || a.plot.is_some() {
        return Err(Error::Usage(
            "a batch writes OUT/NAME/ for each input: use --out-dir OUT, not --report, --glb, --gltf, --bvh or --plot"
                .into(),
        ));
    }
    let out = a.out_dir.clone().unwrap_or_else(|| PathBuf::from("kinsynth-out"));
    if out.exists() && !out.is_dir() {
        return Err(Error::Usage(format!("--out-dir {}: not a folder", out.display())));
    }
    let inputs: Vec<PathBuf> = std::iter::once(a.input.clone()).chain(a.more.iter().cloned()).collect();
    let jobs = jobs_of(&inputs, &out, a.name.as_deref(), quiet)?;
    if a.plan {
        return Ok(jobs.iter().map(|j| format!("{}\t{}\n", j.name, j.input.display())).collect());
    }
    std::fs::create_dir_all(&out).map_err(|source| Error::Write { path: out.clone(), source })?;
    let common = options_text(a)?;

    let mut progress = Progress::new(!quiet && !a.no_summary);
    progress.stage(&format!("solving {} inputs", jobs.len()), Some(jobs.len() as u64));
    let done = std::sync::atomic::AtomicU64::new(0);
    let records: Vec<ClipRecord> = jobs
        .par_iter()
        .map(|job| {
            let r = clip(a, job, &out, &common);
            if let Some(e) = &r.error {
                progress.println(&format!("kinsynth: {e}"));
            }
            progress.set(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            r
        })
        .collect();
    progress.finish();
    let failed = records.iter().filter(|r| r.status == Status::Failed).count();
    // A failed clip's record holds its error (and its folder nothing else), so that a merge of
    // the records tells what the summary tells. Without a summary it is the only word of it.
    for r in records.iter().filter(|r| r.status == Status::Failed) {
        let written = write_record(&out.join(&r.name), r);
        if a.no_summary {
            written?;
        }
    }
    if a.no_summary {
        return Ok(String::new());
    }
    write_summary(&out, &records)?;
    if failed > 0 {
        return Err(Error::Batch { failed, total: records.len(), summary: out.join("summary.json") });
    }
    if !quiet {
        let skipped = records.iter().filter(|r| r.status == Status::Skipped).count();
        eprintln!(
            "{} inputs: {} solved, {skipped} up to date; summary in {}",
            records.len(),
            records.len() - skipped,
            out.join("summary.json").display()
        );
    }
    Ok(String::new())
}

/// Merges job records (or the clip folders holding them; paths relative to `out`, or
/// absolute) into `out`'s summary; `Ok` when none of them failed.
pub fn summarize(records: &[PathBuf], out: &Path) -> Result<String> {
    let mut clips = Vec::with_capacity(records.len());
    for p in records {
        let path = if p.is_absolute() || p.starts_with(out) { p.clone() } else { out.join(p) };
        let path = if path.is_dir() { path.join(RECORD) } else { path };
        let bytes = std::fs::read(&path).map_err(|source| Error::Read { path: path.clone(), source })?;
        let r: ClipRecord = serde_json::from_slice(&bytes).map_err(|e| {
            Error::input(
                &path,
                crate::Location::default().with_line(e.line()),
                format!("not a kinsynth job record: {e}"),
            )
        })?;
        clips.push(r);
    }
    write_summary(out, &clips)?;
    let failed = clips.iter().filter(|r| r.status == Status::Failed).count();
    if failed > 0 {
        return Err(Error::Batch { failed, total: clips.len(), summary: out.join("summary.json") });
    }
    Ok(String::new())
}

/// The inputs in order (a folder's captures, below it too, sorted by path), each with a
/// folder name unique in the batch (ignoring case): the file's stem, then `stem-2`, ...
fn jobs_of(inputs: &[PathBuf], out: &Path, name: Option<&str>, quiet: bool) -> Result<Vec<Job>> {
    let mut files = Vec::new();
    let out_abs = std::fs::canonicalize(out).ok();
    for input in inputs {
        if !input.is_dir() {
            files.push(input.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = Vec::new();
        captures_in(input, out_abs.as_deref(), quiet, &mut found)?;
        if found.is_empty() {
            return Err(Error::Usage(format!("{}: the folder holds no capture", input.display())));
        }
        found.sort();
        files.extend(found);
    }
    if name.is_some() && files.len() != 1 {
        return Err(Error::Usage(format!("--name names one capture's folder; the batch has {}", files.len())));
    }
    let mut seen_paths = HashSet::new();
    let mut taken = HashSet::new();
    let mut jobs = Vec::with_capacity(files.len());
    for input in files {
        // The same file named twice (itself and through its folder) is solved once.
        let key = std::fs::canonicalize(&input).unwrap_or_else(|_| input.clone());
        if !seen_paths.insert(key.clone()) {
            continue;
        }
        if out_abs.as_deref().is_some_and(|o| key.starts_with(o)) {
            continue;
        }
        let stem = match name {
            Some(n) => n.to_owned(),
            None => input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        };
        let stem = if stem.is_empty() || stem == "." || stem == ".." { "clip".to_owned() } else { stem };
        if name.is_some() && (stem.contains(['/', '\\']) || stem.starts_with('.')) {
            return Err(Error::Usage(format!("--name {stem}: a folder name without slashes or a leading dot")));
        }
        let mut candidate = stem.clone();
        let mut k = 1;
        while !taken.insert(candidate.to_lowercase()) {
            k += 1;
            candidate = format!("{stem}-{k}");
        }
        jobs.push(Job { input, name: candidate });
    }
    Ok(jobs)
}

/// Every capture in `folder` and the folders below it, leaving out the batch's output folder
/// and the clip folders of earlier batches (those holding a job record).
fn captures_in(folder: &Path, out: Option<&Path>, quiet: bool, found: &mut Vec<PathBuf>) -> Result<()> {
    let read_err = |source| Error::Read { path: folder.to_owned(), source };
    if folder.join(RECORD).is_file() || out.is_some_and(|o| std::fs::canonicalize(folder).is_ok_and(|f| f == o)) {
        return Ok(());
    }
    for e in std::fs::read_dir(folder).map_err(read_err)? {
        let e = e.map_err(read_err)?;
        let p = e.path();
        // Folders below are searched, but not through symbolic links, which may loop.
        if e.file_type().map_err(read_err)?.is_dir() {
            captures_in(&p, out, quiet, found)?;
            continue;
        }
        // Every kind of capture kinsynth reads, by extension.
        let Ok(kind) = InputKind::of(&p) else { continue };
        if !p.is_file() {
            continue;
        }
        if kind == InputKind::PoseFile && !is_pose_file(&p) {
            if !quiet {
                eprintln!("note: {}: not a pose file; left out of the batch", p.display());
            }
            continue;
        }
        found.push(p);
    }
    Ok(())
}

/// Whether a `.json` file in a folder is a pose file: it says so near its start.
fn is_pose_file(path: &Path) -> bool {
    use std::io::Read;
    let mut head = vec![0u8; 4096];
    let Ok(mut f) = std::fs::File::open(path) else { return true };
    let n = f.read(&mut head).unwrap_or(0);
    String::from_utf8_lossy(&head[..n]).contains("kinsynth-poses")
}

/// The options shared by every input that shape the outputs, with the contents of the files
/// they name, as text to fingerprint.
fn options_text(a: &SolveArgs) -> Result<String> {
    let file = |arg: &str| -> String {
        let p = Path::new(arg);
        if p.is_file() {
            std::fs::read(p).map(|b| format!("{:016x}", fnv1a(&b))).unwrap_or_default()
        } else {
            String::new()
        }
    };
    let map = match &a.capture.map {
        Some(m) => format!("{m}:{}", file(m)),
        None => String::new(),
    };
    Ok(format!(
        "kinsynth {}\ntopology {:?}:{}\nmap {map}\nmarkers {:?}:{}\ninput-units {:?}\nbvh-units {:?}\nreference-frame {}\nno-mesh {}\nup {:?}\nhinge-tolerance-deg {:?}\npoints {:?}:{}\nfps {:?}\n",
        env!("CARGO_PKG_VERSION"),
        a.topology,
        a.topology.as_deref().map(file).unwrap_or_default(),
        a.capture.markers,
        a.capture.markers.as_deref().map(file).unwrap_or_default(),
        a.capture.input_units,
        a.bvh_units,
        a.reference_frame,
        a.no_mesh,
        a.capture.up,
        a.hinge_tolerance_deg,
        a.capture.points,
        a.capture.points.as_deref().map(file).unwrap_or_default(),
        a.capture.fps,
    ))
}

/// 64-bit FNV-1a: a stable fingerprint (not a defence against tampering).
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The outputs of a clip, relative to the output folder.
fn output_names(name: &str) -> BTreeMap<String, String> {
    [("report", "skeleton.json"), ("glb", "animation.glb"), ("bvh", "animation.bvh"), ("plot", "fit.svg")]
        .into_iter()
        .map(|(k, f)| (k.to_owned(), format!("{name}/{f}")))
        .collect()
}

/// Solves one input into `out/NAME/`, or finds it up to date; never fails: an error becomes
/// the record's.
fn clip(a: &SolveArgs, job: &Job, out: &Path, common: &str) -> ClipRecord {
    let start = Instant::now();
    let input = job.input.display().to_string();
    let topology = InputKind::of(&job.input).map(|k| k.default_topology()).unwrap_or_default();
    let options = format!("{:016x}", fnv1a(format!("{common}default-topology {topology}\n").as_bytes()));
    let dir = out.join(&job.name);
    let mut record = ClipRecord {
        input,
        name: job.name.clone(),
        status: Status::Failed,
        error: None,
        frames: None,
        joints: None,
        position_rms_m: None,
        orientation_rms_deg: None,
        warnings: Vec::new(),
        seconds: 0.0,
        outputs: BTreeMap::new(),
        options,
    };
    if !a.force
        && let Some(old) = up_to_date(&job.input, &dir, out, &record)
    {
        return ClipRecord { status: Status::Skipped, ..old };
    }
    // An old record would vouch for outputs about to be replaced.
    let _ = std::fs::remove_file(dir.join(RECORD));
    let outputs = SolveOutputs::in_folder(&dir);
    let result = writable(&job.input, &outputs).and_then(|()| solve_file(a, &job.input, &outputs, true));
    record.seconds = start.elapsed().as_secs_f64();
    match result {
        Ok((skeleton, _)) => {
            let figures = Summary::of(&skeleton);
            record.status = Status::Ok;
            record.frames = Some(figures.frames);
            record.joints = Some(figures.joints);
            record.position_rms_m = Some(figures.position_rms_m);
            record.orientation_rms_deg = Some(figures.orientation_rms_deg);
            record.warnings = skeleton.warnings.iter().map(|w| w.text.clone()).collect();
            record.outputs = output_names(&job.name);
            if let Err(e) = write_record(&dir, &record) {
                // The outputs are complete but nothing vouches for them; say so, and redo them
                // next time.
                return ClipRecord {
                    status: Status::Failed,
                    error: Some(e.to_string()),
                    outputs: BTreeMap::new(),
                    ..record
                };
            }
        }
        Err(e) => {
            // Nothing of a failed clip is left (some outputs may have been renamed into place
            // before one could not be), and the folder goes too if that empties it.
            for p in outputs.paths() {
                if p.is_file() {
                    let _ = std::fs::remove_file(p);
                }
            }
            let _ = std::fs::remove_dir(&dir);
            record.error = Some(e.to_string());
        }
    }
    // Through the record's text and back, as `summarize` sees it, so that both summaries
    // hold the same numbers to the last bit.
    serde_json::to_vec(&record).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or(record)
}

/// The clip's outputs checked as a single solve checks them, before its input is read: no
/// folder, device or read-only file where an output goes, and no input overwritten.
fn writable(input: &Path, outputs: &SolveOutputs) -> Result<()> {
    let flags = ["--report", "--glb", "--gltf", "--bvh", "--plot"];
    let paths = [&outputs.report, &outputs.glb, &outputs.gltf, &outputs.bvh, &outputs.plot];
    let outs: Vec<(&str, &Path)> =
        flags.into_iter().zip(paths).filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::export::outputs::check(&[input], &outs)
}

/// The clip's record if its outputs are up to date: a successful record of the same input
/// and options, every output present and no older than the input.
fn up_to_date(input: &Path, dir: &Path, out: &Path, want: &ClipRecord) -> Option<ClipRecord> {
    let old: ClipRecord = serde_json::from_slice(&std::fs::read(dir.join(RECORD)).ok()?).ok()?;
    if old.status != Status::Ok || old.input != want.input || old.options != want.options || old.name != want.name {
        return None;
    }
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let input_time: SystemTime = modified(input)?;
    let all_newer = old.outputs.values().all(|o| modified(&out.join(o)).is_some_and(|t| t >= input_time));
    (all_newer && !old.outputs.is_empty()).then_some(old)
}

/// Writes `dir/job.json` (through a temporary file).
fn write_record(dir: &Path, record: &ClipRecord) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Write { path: dir.to_owned(), source })?;
    let mut staged = Staged::new();
    staged.write(&dir.join(RECORD), |w| {
        serde_json::to_writer_pretty(&mut *w, record).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    staged.commit()
}

/// Writes `out/summary.json` and `out/summary.csv`.
fn write_summary(out: &Path, clips: &[ClipRecord]) -> Result<()> {
    let summary = BatchSummary {
        format: "kinsynth-batch-summary",
        version: 1,
        inputs: clips.len(),
        failed: clips.iter().filter(|r| r.status == Status::Failed).count(),
        skipped: clips.iter().filter(|r| r.status == Status::Skipped).count(),
        clips,
    };
    let mut staged = Staged::new();
    staged.write(&out.join("summary.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &summary).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    staged.write(&out.join("summary.csv"), |w| w.write_all(csv(clips).as_bytes()))?;
    staged.commit()
}

/// The summary as CSV (RFC 4180): one row per input, warnings counted and joined by " | ".
fn csv(clips: &[ClipRecord]) -> String {
    let field = |s: &str| {
        if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_owned() }
    };
    let num = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    let count = |x: Option<usize>| x.map(|v| v.to_string()).unwrap_or_default();
    let mut s = String::from(
        "input,name,status,error,frames,joints,position_rms_m,orientation_rms_deg,warning_count,warnings,seconds,report,glb,bvh,plot\n",
    );
    for r in clips {
        let status = match r.status {
            Status::Ok => "ok",
            Status::Skipped => "skipped",
            Status::Failed => "failed",
        };
        let out = |k: &str| r.outputs.get(k).map(String::as_str).unwrap_or_default().to_owned();
        let row = [
            field(&r.input),
            field(&r.name),
            status.to_owned(),
            field(r.error.as_deref().unwrap_or_default()),
            count(r.frames),
            count(r.joints),
            num(r.position_rms_m),
            num(r.orientation_rms_deg),
            r.warnings.len().to_string(),
            field(&r.warnings.join(" | ")),
            format!("{:.3}", r.seconds),
            field(&out("report")),
            field(&out("glb")),
            field(&out("bvh")),
            field(&out("plot")),
        ];
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_commas_quotes_and_line_breaks() {
        let r = ClipRecord {
            input: "a,b.bvh".into(),
            name: "a\"b".into(),
            status: Status::Failed,
            error: Some("line 1\nline 2".into()),
            frames: None,
            joints: None,
            position_rms_m: None,
            orientation_rms_deg: None,
            warnings: vec![],
            seconds: 0.5,
            outputs: BTreeMap::new(),
            options: "0".into(),
        };
        let text = csv(&[r]);
        let row = text.lines().skip(1).collect::<Vec<_>>().join("\n");
        assert_eq!(row, "\"a,b.bvh\",\"a\"\"b\",failed,\"line 1\nline 2\",,,,,0,,0.500,,,,");
    }

    #[test]
    fn fingerprints_differ_with_any_byte() {
        assert_ne!(fnv1a(b"reference-frame 0"), fnv1a(b"reference-frame 1"));
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
    }
}
