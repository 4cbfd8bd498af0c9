//! The wall around `c3dio`. c3dio 0.8 trusts the file: a corrupt header or parameter section
//! makes it index past its buffers, underflow block numbers and allocate gigabytes before it
//! checks anything. So the header and the parameter section are checked here first, walking
//! the records exactly as c3dio will, and every count that sizes an allocation is held against
//! what the file's size can hold. c3dio then runs under `catch_unwind` as the last guard, with
//! a silent panic hook, so a case this check misses is still one clean error line.
//!
//! Why a wall and not a patched c3dio (`[patch.crates-io]`): the panics sit in a dozen places
//! of a crate we do not maintain (parameters, points, analog, events, forces), a patched copy
//! would have to live in this repository and be carried across c3dio's releases, and a wall
//! also covers the panics nobody has found yet. The cost is that unwinding must stay on in
//! release builds (`panic = "unwind"`, Rust's default; Cargo.toml's profiles do not change it).

use crate::error::{Error, Location, Result};
use std::io::Read;
use std::path::Path;

/// One C3D block.
const BLOCK: usize = 512;
/// What c3dio may allocate for the header's frames × points beyond three times the file's
/// size (its grid takes 24 bytes per point and frame, the file 8 or 16).
const HEADER_GRID_SLACK: usize = 16 << 20;
/// The C3D specification allows at most this many dimensions for a parameter.
const MAX_DIMENSIONS: usize = 7;

/// Reads a C3D file through c3dio, after [`check`], with c3dio's panics caught.
pub fn load(path: &Path) -> Result<c3dio::C3d> {
    let bad = |m: String| Error::input(path, Location::default(), format!("not a readable C3D file: {m}"));
    let head = read_head(path)?;
    check(&head.bytes, head.file_len).map_err(bad)?;
    let owned = path.to_path_buf();
    // Boxed: c3dio's error type is large.
    match quietly(move || c3dio::C3d::load_path(owned).map_err(Box::new)) {
        Some(Ok(c3d)) => Ok(c3d),
        Some(Err(e)) => Err(bad(describe(&e))),
        None => Err(bad("its contents are inconsistent (the C3D reader gave up on them)".into())),
    }
}

/// The header and parameter blocks of a file (at most what the data-start word points at)
/// and the file's whole length.
struct Head {
    bytes: Vec<u8>,
    file_len: u64,
}

fn read_head(path: &Path) -> Result<Head> {
    let err = |source| Error::Read { path: path.to_owned(), source };
    let mut file = std::fs::File::open(path).map_err(err)?;
    let file_len = file.metadata().map_err(err)?.len();
    // The data-start word is 16 bits: the parameter section ends within 65535 blocks.
    let want = file_len.min((u16::MAX as u64) * BLOCK as u64);
    let mut bytes = Vec::with_capacity(want as usize);
    file.by_ref().take(want).read_to_end(&mut bytes).map_err(err)?;
    Ok(Head { bytes, file_len })
}

/// Runs `f` with panics caught and the panic message kept off stderr.
fn quietly<T>(f: impl FnOnce() -> T) -> Option<T> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    std::panic::set_hook(hook);
    out.ok()
}

/// A c3dio error in words (its `Display` is its `Debug`).
fn describe(e: &c3dio::C3dParseError) -> String {
    use c3dio::C3dParseError as E;
    match e {
        E::ReadError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => "the file ends early".into(),
        E::ReadError(io) => format!("reading failed ({io})"),
        E::InsufficientBlocks(what) => format!("the file is too short for its {what} section"),
        E::InvalidProcessorType => "the processor type is not Intel, DEC or MIPS".into(),
        E::InvalidDataType => "a parameter has an unknown data type".into(),
        E::MissingGroup(g) | E::GroupNotFound(g) => format!("group {g} is missing"),
        E::MissingParameter(p) | E::RequiredParameterNotFound(p) => format!("parameter {p} is missing"),
        E::ParameterNotFound(g, p) => format!("parameter {g}:{p} is missing"),
        E::AnalogBytesPerFrameMismatch => "the analog sample counts of the header and ANALOG disagree".into(),
        E::FrameRateMismatch(a, b) => format!("the header's frame rate {a} and POINT:RATE {b} disagree"),
        E::ScaleFactorMismatch(a, b) => format!("the header's scale factor {a} and POINT:SCALE {b} disagree"),
        E::NumFramesMismatch(a, b) => format!("frame counts {a} and {b} disagree"),
        E::TooManyEvents(n) => format!("{n} events, more than the header can hold"),
        E::AnalogOffsetScaleMismatch | E::InsufficientAnalogOffsets => {
            "ANALOG:OFFSET and ANALOG:SCALE do not match ANALOG:USED".into()
        }
        E::InvalidParameterDimensions(p) | E::InvalidParameterType(p) | E::InvalidParameterFormat(p) => {
            format!("parameter {p} has the wrong shape or type")
        }
        E::InvalidData(_, what) => format!("parameter {what} holds a value that is not allowed"),
        E::InvalidEventLabel(..) | E::MissingEventTime(_) | E::MissingEventLabel(_) | E::NoParameterTimeEvents => {
            "its events are inconsistent".into()
        }
        _ => "its header or parameter section is corrupt".into(),
    }
}

/// A parameter record as c3dio will read it.
struct Param<'a> {
    group: i8,
    name: String,
    kind: i8,
    data: &'a [u8],
}

/// Checks the header and parameter section of a C3D file (`head`: its first bytes, `file_len`
/// its size) so that c3dio cannot index out of bounds or allocate beyond the file's size.
pub fn check(head: &[u8], file_len: u64) -> std::result::Result<(), String> {
    if head.len() < BLOCK {
        return Err(format!("{} bytes, shorter than a C3D header (512)", head.len()));
    }
    let param_start = head[0] as usize;
    if param_start < 2 {
        return Err(format!("the header puts the parameters at block {param_start}; they start at block 2 or later"));
    }
    let first = BLOCK * (param_start - 1);
    if head.len() < first + BLOCK {
        return Err(format!("the parameter block {param_start} lies past the end of the file"));
    }
    let processor = head[first + 3];
    let big_endian = match processor {
        0x54 | 0x55 => false,
        0x56 => true,
        p => return Err(format!("processor type {p} is not Intel (84), DEC (85) or MIPS (86)")),
    };
    let word = |b: &[u8], i: usize| -> u16 {
        let w = [b[i], b[i + 1]];
        if big_endian { u16::from_be_bytes(w) } else { u16::from_le_bytes(w) }
    };
    let points = word(head, 2) as usize;
    let analog_per_frame = word(head, 4) as usize;
    let (first_frame, last_frame) = (word(head, 6), word(head, 8));
    let data_start = word(head, 16) as usize;
    let analog_per_channel = word(head, 18) as usize;
    if data_start <= param_start {
        return Err(format!("the data starts at block {data_start}, not after the parameters (block {param_start})"));
    }
    let data_offset = BLOCK * (data_start - 1);
    if (file_len as usize) < BLOCK * data_start || head.len() < data_offset {
        return Err(format!("the data block {data_start} lies past the end of the file"));
    }
    if last_frame < first_frame {
        return Err(format!("the header's last frame {last_frame} is before its first frame {first_frame}"));
    }
    if points == 0 {
        return Err("the file holds no 3D points".into());
    }
    // c3dio allocates a grid of the header's frames × points (24 bytes each) before it reads
    // any data: the header may not declare more than the file could plausibly hold.
    let declared = (last_frame - first_frame) as usize + 1;
    let grid = declared * points * 24;
    if grid > HEADER_GRID_SLACK + 3 * file_len as usize {
        return Err(format!(
            "the header declares {declared} frames of {points} points, far more than the file's {file_len} bytes hold"
        ));
    }
    let params = walk(&head[first..data_offset], big_endian)?;
    let group_id = |name: &str| -> Option<i8> {
        params.iter().find(|p| p.kind == 0 && p.name.eq_ignore_ascii_case(name)).map(|p| p.group)
    };
    let find = |group: &str, name: &str| -> Option<&Param> {
        let g = group_id(group)?;
        params.iter().find(|p| p.kind != 0 && p.group == g && p.name.eq_ignore_ascii_case(name))
    };
    let integer = |p: &Param| -> Option<i64> {
        match p.kind {
            2 if p.data.len() >= 2 => Some(word(p.data, 0) as i16 as i64),
            1 if !p.data.is_empty() => Some(p.data[0] as i64),
            4 if p.data.len() >= 4 => {
                let b = [p.data[0], p.data[1], p.data[2], p.data[3]];
                let v = if big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) };
                v.is_finite().then_some(v.abs().min(1e12) as i64)
            }
            _ => None,
        }
    };
    let analog_used = find("ANALOG", "USED").and_then(integer).unwrap_or(0).max(0) as usize;
    // c3dio sizes its analog grid by frames × samples per channel × channels before it checks
    // them against the header's total: a header that disagrees is refused here instead.
    if analog_used * analog_per_channel != analog_per_frame && (analog_used > 0 || analog_per_frame > 0) {
        return Err(format!(
            "the header's {analog_per_frame} analog samples per frame are not ANALOG:USED {analog_used} × {analog_per_channel} samples per channel"
        ));
    }
    // Every frame count c3dio reads is capped by the data only when a frame has some bytes,
    // which the points guarantee; the data itself then bounds what it allocates.
    // A negative scale factor means float data; DEC keeps the sign bit in the second byte.
    let float = match processor {
        0x55 => head[13] & 0x80 != 0,
        0x56 => head[12] & 0x80 != 0,
        _ => head[15] & 0x80 != 0,
    };
    let word_bytes = if float { 4 } else { 2 };
    let frame_bytes = points * 4 * word_bytes + analog_per_frame * word_bytes;
    let data_bytes = file_len as usize - data_offset;
    if data_bytes < frame_bytes {
        return Err(format!(
            "the data section ({data_bytes} bytes) holds not even one frame of {points} points ({frame_bytes} bytes)"
        ));
    }
    Ok(())
}

/// Walks the parameter records from the section's fifth byte as c3dio does (each record's
/// offset word pointing at the next), checking every byte it will touch.
fn walk(section: &[u8], big_endian: bool) -> std::result::Result<Vec<Param<'_>>, String> {
    let word = |i: usize| -> u16 {
        let w = [section[i], section[i + 1]];
        if big_endian { u16::from_be_bytes(w) } else { u16::from_le_bytes(w) }
    };
    let short = |i: usize| format!("a parameter record at byte {i} runs past the parameter section");
    let mut out = Vec::new();
    let mut index = 4usize;
    while index != 0 && index + 1 < section.len() {
        let id = section[index + 1] as i8;
        if id == 0 {
            break;
        }
        let start = index;
        let name_len = (section[index] as i8).unsigned_abs() as usize;
        let mut i = index + 2;
        if i + name_len + 2 > section.len() {
            return Err(short(start));
        }
        let name: String = section[i..i + name_len].iter().map(|&b| b as char).collect();
        i += name_len;
        let next = word(i) as usize + i;
        i += 2;
        if id < 0 {
            // A group: its id (negated), name, next offset and description.
            if i + 1 > section.len() || i + 1 + section[i] as usize > section.len() {
                return Err(short(start));
            }
            out.push(Param { group: id.unsigned_abs() as i8, name, kind: 0, data: &[] });
        } else {
            if i + 2 > section.len() {
                return Err(short(start));
            }
            let kind = section[i] as i8;
            let size = match kind {
                -1 | 1 => 1,
                2 => 2,
                4 => 4,
                k => return Err(format!("parameter {name} has data type {k}, not -1, 1, 2 or 4")),
            };
            let ndims = section[i + 1] as usize;
            i += 2;
            if ndims > MAX_DIMENSIONS {
                return Err(format!("parameter {name} has {ndims} dimensions, at most {MAX_DIMENSIONS} are allowed"));
            }
            if i + ndims > section.len() {
                return Err(short(start));
            }
            let raw: Vec<usize> = section[i..i + ndims].iter().map(|&d| d as usize).collect();
            i += ndims;
            if kind != -1 && raw.contains(&0) {
                return Err(format!("parameter {name} has a dimension of 0 and so no value"));
            }
            // c3dio drops dimensions of 0 (and of 1 for numbers) before it multiplies them.
            let count: usize = raw.iter().copied().filter(|&d| d != 0 && (kind == -1 || d != 1)).product();
            let bytes = count * size;
            if i + bytes + 1 > section.len() || i + bytes + 1 + section[i + bytes] as usize > section.len() {
                return Err(short(start));
            }
            out.push(Param { group: id, name, kind, data: &section[i..i + bytes] });
        }
        // c3dio follows the offset word; it always moves forward, so this ends.
        index = next;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_or_zero_block_header_is_refused() {
        assert!(check(&[0u8; 100], 100).unwrap_err().contains("shorter"));
        let mut h = vec![0u8; 2048];
        h[0] = 0;
        assert!(check(&h, 2048).unwrap_err().contains("block 0"));
        h[0] = 2;
        h[BLOCK + 3] = 0x54;
        h[16] = 1;
        assert!(check(&h, 2048).unwrap_err().contains("not after the parameters"), "{:?}", check(&h, 2048));
    }

    #[test]
    fn a_panic_inside_is_caught_quietly() {
        assert_eq!(quietly(|| 5), Some(5));
        assert_eq!(quietly(|| -> i32 { panic!("inside") }), None);
    }
}
