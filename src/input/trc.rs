//! TRC, OpenSim's marker text format: a `PathFileType` line, a line of header names
//! (`DataRate CameraRate NumFrames NumMarkers Units ...`) and their values, the marker names
//! after `Frame#` and `Time` (each over three columns), a line of `X1 Y1 Z1 ...`, then one row
//! per frame. Missing values are empty cells, `NaN` or three exact zeros.

use super::points::{Points, cell, clip, point};
use crate::error::{Error, Location, Result};
use nalgebra::Vector3;
use std::path::Path;

/// Splits a TRC line into cells: at tabs where the line has any, else at runs of spaces.
fn cells(line: &str) -> Vec<&str> {
    if line.contains('\t') { line.split('\t').collect() } else { line.split_whitespace().collect() }
}

/// Parses the text of a TRC file.
pub fn parse(path: &Path, text: &str) -> Result<Points> {
    let bad = |line: usize, field: &str, m: String| Error::input(path, Location::field(field).with_line(line), m);
    let lines: Vec<&str> = text.lines().map(|l| l.trim_end_matches('\r')).collect();
    if !lines.first().is_some_and(|l| l.starts_with("PathFileType")) {
        return Err(Error::input(
            path,
            Location::default().with_line(1),
            "not a TRC file: it does not start with PathFileType",
        ));
    }
    if lines.len() < 5 {
        return Err(Error::input(
            path,
            Location::default().with_line(lines.len()),
            "the header ends early: a TRC file has five header lines before the data",
        ));
    }
    let keys = cells(lines[1]);
    let values = cells(lines[2]);
    let value = |key: &str| -> Option<&str> {
        keys.iter().position(|k| k.trim().eq_ignore_ascii_case(key)).and_then(|i| values.get(i)).map(|v| v.trim())
    };
    let rate: f64 = match value("DataRate").or(value("CameraRate")) {
        Some(v) => v.parse().map_err(|_| bad(3, "DataRate", format!("\"{}\" is not a number", clip(v))))?,
        None => return Err(bad(2, "DataRate", "missing from the header".into())),
    };
    if !(rate.is_finite() && rate > 0.0 && rate <= 1e5) {
        return Err(bad(3, "DataRate", format!("{rate} is not a frame rate")));
    }
    let units = match value("Units").map(str::to_ascii_lowercase).as_deref() {
        Some("mm") => Some((0.001, "mm".to_owned())),
        Some("cm") => Some((0.01, "cm".to_owned())),
        Some("m") => Some((1.0, "m".to_owned())),
        Some(other) => return Err(bad(3, "Units", format!("\"{}\" is not mm, cm or m", clip(other)))),
        None => None,
    };
    let names: Vec<String> =
        cells(lines[3]).iter().skip(2).map(|n| n.trim()).filter(|n| !n.is_empty()).map(str::to_owned).collect();
    if names.is_empty() {
        return Err(bad(4, "markers", "the marker-name line names no markers".into()));
    }
    if let Some(n) = value("NumMarkers").and_then(|v| v.parse::<usize>().ok())
        && n != names.len()
    {
        return Err(bad(4, "NumMarkers", format!("the header says {n} markers, the name line has {}", names.len())));
    }
    // The X1 Y1 Z1 line, then maybe a blank line, then the data.
    let mut positions: Vec<Vec<Option<Vector3<f64>>>> = vec![Vec::new(); names.len()];
    let mut skipped = 0usize;
    for (i, line) in lines.iter().enumerate().skip(5) {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let c = cells(line);
        if c.len() < 2 {
            return Err(bad(n, "Frame#", format!("\"{}\" is not a frame row", clip(line))));
        }
        if c.len() > 2 + 3 * names.len() && c[2 + 3 * names.len()..].iter().any(|x| !x.trim().is_empty()) {
            return Err(bad(
                n,
                "row",
                format!("{} cells, {} markers need {}", c.len(), names.len(), 2 + 3 * names.len()),
            ));
        }
        for (k, name) in names.iter().enumerate() {
            let at = |a: usize, axis: &str| -> Result<Option<f64>> {
                cell(path, n, &format!("{name} {axis}"), c.get(2 + 3 * k + a).copied().unwrap_or(""))
            };
            positions[k].push(point(at(0, "X")?, at(1, "Y")?, at(2, "Z")?));
        }
        if c.len() < 2 + 3 * names.len() {
            skipped += 1;
        }
    }
    let frames = positions[0].len();
    if frames == 0 {
        return Err(Error::input(path, Location::default(), "the file holds no frames"));
    }
    let mut notes = vec![format!("TRC: {} markers, {frames} frames at {rate} fps", names.len())];
    if skipped > 0 {
        notes.push(format!("{skipped} rows end early; their last markers are missing"));
    }
    if let Some(n) = value("NumFrames").and_then(|v| v.parse::<usize>().ok())
        && n != frames
    {
        notes.push(format!("the header says {n} frames, the file holds {frames}"));
    }
    Ok(Points { source: path.to_owned(), labels: names, positions, frame_rate: rate, frames, units, y_up: None, notes })
}

/// Writes points (metres, Y up) as a TRC file in millimetres.
pub fn write(points: &Points, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let name = points.source.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    writeln!(out, "PathFileType\t4\t(X/Y/Z)\t{name}")?;
    writeln!(
        out,
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"
    )?;
    let r = points.frame_rate;
    writeln!(out, "{r}\t{r}\t{}\t{}\tmm\t{r}\t1\t{}", points.frames, points.labels.len(), points.frames)?;
    let mut head = String::from("Frame#\tTime");
    let mut axes = String::from("\t");
    for (k, l) in points.labels.iter().enumerate() {
        head += &format!("\t{l}\t\t");
        axes += &format!("\tX{0}\tY{0}\tZ{0}", k + 1);
    }
    writeln!(out, "{head}")?;
    writeln!(out, "{axes}")?;
    writeln!(out)?;
    for f in 0..points.frames {
        let mut row = format!("{}\t{:.6}", f + 1, f as f64 / r);
        for track in &points.positions {
            match track[f] {
                Some(p) => row += &format!("\t{:.5}\t{:.5}\t{:.5}", p.x * 1e3, p.y * 1e3, p.z * 1e3),
                None => row += "\t\t\t",
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "PathFileType\t4\t(X/Y/Z)\tdemo.trc\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
100.00\t100.00\t3\t2\tmm\t100.00\t1\t3\n\
Frame#\tTime\tLKNE\t\t\tRKNE\t\t\n\
\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\
\n\
1\t0.00\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\n\
2\t0.01\t\t\t\t4.0\t5.0\t6.5\n\
3\t0.02\tNaN\tNaN\tNaN\t0\t0\t0\n";

    #[test]
    fn reads_names_rate_units_and_missing_points() {
        let p = parse(Path::new("demo.trc"), SAMPLE).unwrap();
        assert_eq!(p.labels, ["LKNE", "RKNE"]);
        assert_eq!(p.frames, 3);
        assert_eq!(p.frame_rate, 100.0);
        assert_eq!(p.units.as_ref().unwrap().1, "mm");
        assert_eq!(p.positions[0][0], Some(Vector3::new(1.0, 2.0, 3.0)));
        assert_eq!(p.positions[0][1], None);
        assert_eq!(p.positions[0][2], None);
        assert_eq!(p.positions[1][1], Some(Vector3::new(4.0, 5.0, 6.5)));
        assert_eq!(p.positions[1][2], None);
    }

    #[test]
    fn a_bad_number_names_the_line_and_the_marker() {
        let text = SAMPLE.replace("6.5", "6,5x");
        let e = parse(Path::new("demo.trc"), &text).unwrap_err().to_string();
        assert_eq!(e, "demo.trc: line 8, field RKNE Z: \"6,5x\" is not a number");
    }

    #[test]
    fn written_files_read_back() {
        let p = parse(Path::new("demo.trc"), SAMPLE).unwrap();
        let mut m = p.clone();
        for t in &mut m.positions {
            for v in t.iter_mut().flatten() {
                *v *= 0.001;
            }
        }
        let mut buf = Vec::new();
        write(&m, &mut buf).unwrap();
        let back = parse(Path::new("x.trc"), std::str::from_utf8(&buf).unwrap()).unwrap();
        assert_eq!(back.labels, p.labels);
        for (a, b) in back.positions.iter().flatten().zip(p.positions.iter().flatten()) {
            match (a, b) {
                (Some(a), Some(b)) => assert!((a - b).norm() < 1e-4),
                (None, None) => {}
                _ => panic!("missing points differ"),
            }
        }
    }
}
