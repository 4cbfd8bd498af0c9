//! CSV point trajectories: a header row naming `NAME_x, NAME_y, NAME_z` columns (any case),
//! an optional `time` (seconds) or `frame` column, one row per frame. FreeMoCap writes its
//! body keypoints this way. Missing values are empty cells, `NaN` or three exact zeros.

use super::points::{Points, cell, clip, point};
use crate::error::{Error, Location, Result};
use nalgebra::Vector3;
use std::path::Path;

/// The frame rate taken when the file has no time column and none is given.
pub const DEFAULT_FPS: f64 = 30.0;

/// Parses the text of a CSV point file; `fps` is the frame rate when there is no time column.
pub fn parse(path: &Path, text: &str, fps: Option<f64>) -> Result<Points> {
    let mut lines =
        text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r'))).filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Error::input(path, Location::default(), "the file is empty"));
    };
    let sep = [',', ';', '\t'].into_iter().max_by_key(|c| header.matches(*c).count()).unwrap_or(',');
    let columns: Vec<String> = header.split(sep).map(|c| c.trim().trim_matches('"').to_owned()).collect();
    let mut labels: Vec<String> = Vec::new();
    let mut axes: Vec<[Option<usize>; 3]> = Vec::new();
    let mut time_col = None;
    let mut ignored = Vec::new();
    for (i, c) in columns.iter().enumerate() {
        let lower = c.to_ascii_lowercase();
        if lower == "time" || lower == "timestamp" || lower == "time_s" {
            time_col = Some(i);
            continue;
        }
        if lower == "frame" || lower == "frame#" || lower.is_empty() {
            continue;
        }
        let split = ["_x", "_y", "_z"].iter().position(|s| lower.ends_with(s));
        let Some(a) = split else {
            ignored.push(c.clone());
            continue;
        };
        let name = &c[..c.len() - 2];
        let k = match labels.iter().position(|l| l == name) {
            Some(k) => k,
            None => {
                labels.push(name.to_owned());
                axes.push([None; 3]);
                labels.len() - 1
            }
        };
        if axes[k][a].is_some() {
            return Err(Error::input(path, Location::field(c).with_line(1), "this column appears twice"));
        }
        axes[k][a] = Some(i);
    }
    if let Some((k, _)) = axes.iter().enumerate().find(|(_, a)| a.iter().any(Option::is_none)) {
        return Err(Error::input(
            path,
            Location::field(&labels[k]).with_line(1),
            "needs the three columns NAME_x, NAME_y and NAME_z",
        ));
    }
    if labels.is_empty() {
        return Err(Error::input(
            path,
            Location::default().with_line(1),
            "no NAME_x, NAME_y, NAME_z columns in the header",
        ));
    }
    let mut positions: Vec<Vec<Option<Vector3<f64>>>> = vec![Vec::new(); labels.len()];
    let mut times = Vec::new();
    for (n, line) in lines {
        let c: Vec<&str> = line.split(sep).collect();
        if c.len() > columns.len() {
            return Err(Error::input(
                path,
                Location::default().with_line(n),
                format!("{} cells, the header has {} columns", c.len(), columns.len()),
            ));
        }
        let get = |i: usize| c.get(i).map(|s| s.trim().trim_matches('"')).unwrap_or("");
        for (k, a) in axes.iter().enumerate() {
            let v = |x: usize, s: &str| cell(path, n, &format!("{}_{s}", labels[k]), get(a[x].expect("checked")));
            positions[k].push(point(v(0, "x")?, v(1, "y")?, v(2, "z")?));
        }
        if let Some(t) = time_col {
            times.push(cell(path, n, &columns[t], get(t))?);
        }
    }
    let frames = positions[0].len();
    if frames == 0 {
        return Err(Error::input(path, Location::default(), "the file holds no frames"));
    }
    let mut notes = vec![format!("CSV: {} points, {frames} frames", labels.len())];
    if !ignored.is_empty() {
        let mut shown: Vec<String> = ignored.iter().take(6).map(|s| clip(s)).collect();
        if ignored.len() > 6 {
            shown.push("…".into());
        }
        notes.push(format!("columns left out (not NAME_x/_y/_z): {}", shown.join(", ")));
    }
    let frame_rate = match (fps, time_col) {
        (Some(f), _) => f,
        (None, Some(_)) => {
            let mut d: Vec<f64> = times.windows(2).filter_map(|w| Some(w[1]? - w[0]?)).filter(|d| *d > 0.0).collect();
            d.sort_by(f64::total_cmp);
            match d.get(d.len() / 2) {
                Some(&dt) => {
                    let r = 1.0 / dt;
                    notes.push(format!("frame rate {r:.3} fps from the time column"));
                    r
                }
                None => {
                    return Err(Error::input(
                        path,
                        Location::field(&columns[time_col.expect("some")]),
                        "the time column does not increase; give --fps",
                    ));
                }
            }
        }
        (None, None) => {
            notes.push(format!("no time column: frame rate taken as {DEFAULT_FPS} fps (--fps sets it)"));
            DEFAULT_FPS
        }
    };
    if !(frame_rate.is_finite() && frame_rate > 0.0) {
        return Err(Error::input(path, Location::field("time"), format!("frame rate {frame_rate} is not positive")));
    }
    Ok(Points { source: path.to_owned(), labels, positions, frame_rate, frames, units: None, y_up: None, notes })
}

/// Writes points (metres, Y up) as CSV in metres with a `time` column.
pub fn write(points: &Points, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let mut head = String::from("time");
    for l in &points.labels {
        head += &format!(",{l}_x,{l}_y,{l}_z");
    }
    writeln!(out, "{head}")?;
    for f in 0..points.frames {
        let mut row = format!("{:.6}", f as f64 / points.frame_rate);
        for track in &points.positions {
            match track[f] {
                Some(p) => row += &format!(",{:.7},{:.7},{:.7}", p.x, p.y, p.z),
                None => row += ",,,",
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_columns_time_and_missing_values() {
        let text = "time,nose_x,nose_y,nose_z,extra,left_hip_x,left_hip_y,left_hip_z\n\
                    0.0,1,2,3,9,4,5,6\n\
                    0.02,,,,9,NaN,5,6\n\
                    0.04,0,0,0,9,4,5,7\n";
        let p = parse(Path::new("a.csv"), text, None).unwrap();
        assert_eq!(p.labels, ["nose", "left_hip"]);
        assert!((p.frame_rate - 50.0).abs() < 1e-9);
        assert_eq!(p.positions[0], [Some(Vector3::new(1.0, 2.0, 3.0)), None, None]);
        assert_eq!(p.positions[1][1], None);
        assert_eq!(p.positions[1][2], Some(Vector3::new(4.0, 5.0, 7.0)));
        assert!(p.notes.iter().any(|n| n.contains("extra")));
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let e = parse(Path::new("a.csv"), "a_x,a_y,a_z\n1,2,3\n1,x,3\n", None).unwrap_err().to_string();
        assert_eq!(e, "a.csv: line 3, field a_y: \"x\" is not a number");
        let e = parse(Path::new("a.csv"), "a_x,a_y\n1,2\n", None).unwrap_err().to_string();
        assert!(e.contains("field a") && e.contains("NAME_x"), "{e}");
        let p = parse(Path::new("a.csv"), "a_x,a_y,a_z\n1,2,3\n", Some(120.0)).unwrap();
        assert_eq!(p.frame_rate, 120.0);
    }
}
