//! The in-memory capture: named segments, each with one optional rigid pose per frame.

use crate::error::{Error, Location, Result};
use crate::frame_set::FrameSet;
use nalgebra::Isometry3;
use rustc_hash::FxHashMap;
use std::path::PathBuf;

/// One measured body segment: its pose in world (Y-up, metres) in every frame, where it was
/// measured.
#[derive(Debug, Clone)]
pub struct SegmentTrack {
    pub name: String,
    pub poses: Poses,
}

/// One segment's pose in every frame, measured or not: a pose per frame (the identity where
/// the segment was not measured) and a flag per frame for whether it was. Poses map
/// segment-local coordinates to world. Kept apart, they take 56 bytes and a bit a frame, where
/// `Option<Isometry3<f64>>` takes 64 bytes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Poses {
    values: Vec<Isometry3<f64>>,
    measured: FrameSet,
}

impl Poses {
    /// No frames yet, with room for `frames`.
    pub fn with_capacity(frames: usize) -> Poses {
        Poses { values: Vec::with_capacity(frames), measured: FrameSet::with_capacity(frames) }
    }

    /// Adds a frame at the end: its pose, `None` where the segment was not measured.
    pub fn push(&mut self, pose: Option<Isometry3<f64>>) {
        self.values.push(pose.unwrap_or_else(Isometry3::identity));
        self.measured.push(pose.is_some());
    }

    /// Frame `f`'s pose; `None` where the segment was not measured.
    pub fn set(&mut self, f: usize, pose: Option<Isometry3<f64>>) {
        self.values[f] = pose.unwrap_or_else(Isometry3::identity);
        self.measured.set(f, pose.is_some());
    }

    /// The pose of frame `f` to change, where the segment was measured.
    pub fn get_mut(&mut self, f: usize) -> Option<&mut Isometry3<f64>> {
        self.measured.get(f).then(|| &mut self.values[f])
    }

    /// Every measured pose, to change in place.
    pub fn measured_mut(&mut self) -> impl Iterator<Item = &mut Isometry3<f64>> {
        let measured = &self.measured;
        self.values.iter_mut().enumerate().filter(|(f, _)| measured.get(*f)).map(|(_, p)| p)
    }

    /// All the frames, to read.
    pub fn track(&self) -> Track<'_> {
        Track { values: &self.values, measured: &self.measured, start: 0 }
    }

    /// The number of frames.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Frame `f`'s pose, `None` where the segment was not measured. Panics past the end.
    pub fn get(&self, f: usize) -> Option<&Isometry3<f64>> {
        self.track().get(f)
    }

    /// Each frame's pose in order, `None` where the segment was not measured.
    pub fn iter(&self) -> impl Iterator<Item = Option<&Isometry3<f64>>> + Clone + '_ {
        self.track().iter()
    }
}

impl FromIterator<Option<Isometry3<f64>>> for Poses {
    fn from_iter<I: IntoIterator<Item = Option<Isometry3<f64>>>>(iter: I) -> Poses {
        let iter = iter.into_iter();
        let mut poses = Poses::with_capacity(iter.size_hint().0);
        for p in iter {
            poses.push(p);
        }
        poses
    }
}

impl<'a> IntoIterator for &'a Poses {
    type Item = Option<&'a Isometry3<f64>>;
    type IntoIter = Box<dyn Iterator<Item = Option<&'a Isometry3<f64>>> + 'a>;
    fn into_iter(self) -> Self::IntoIter {
        Box::new(self.iter())
    }
}

impl From<Vec<Option<Isometry3<f64>>>> for Poses {
    fn from(v: Vec<Option<Isometry3<f64>>>) -> Poses {
        v.into_iter().collect()
    }
}

/// Consecutive frames of a segment's [`Poses`], to read; frame 0 is the first of them.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    values: &'a [Isometry3<f64>],
    measured: &'a FrameSet,
    /// The frame of `measured` that is frame 0 here.
    start: usize,
}

impl<'a> Track<'a> {
    /// The number of frames.
    pub fn len(self) -> usize {
        self.values.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(self) -> bool {
        self.values.is_empty()
    }

    /// Frame `f`'s pose, `None` where the segment was not measured. Panics past the end.
    #[inline]
    pub fn get(self, f: usize) -> Option<&'a Isometry3<f64>> {
        let pose = &self.values[f];
        self.measured.get(self.start + f).then_some(pose)
    }

    /// Whether frame `f` was measured.
    #[inline]
    pub fn is_measured(self, f: usize) -> bool {
        assert!(f < self.values.len());
        self.measured.get(self.start + f)
    }

    /// Each frame's pose in order, `None` where the segment was not measured.
    pub fn iter(self) -> impl Iterator<Item = Option<&'a Isometry3<f64>>> + Clone + 'a {
        let (measured, start) = (self.measured, self.start);
        self.values.iter().enumerate().map(move |(f, p)| measured.get(start + f).then_some(p))
    }

    /// Frames `range` of these.
    pub fn slice(self, range: std::ops::Range<usize>) -> Track<'a> {
        Track { values: &self.values[range.clone()], measured: self.measured, start: self.start + range.start }
    }
}

/// One of several characters in a capture (a BVH with several humanoids under one root).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Character {
    /// The segment the character starts at.
    pub root: String,
    /// The segment playing each `human-pelvis` segment.
    pub roles: std::collections::BTreeMap<String, String>,
}

/// A capture: segments x frames of rigid poses, already converted to metres and Y-up.
#[derive(Debug, Clone)]
pub struct Capture {
    /// The file the capture came from, for messages.
    pub source: PathBuf,
    /// Frames per second; frame `f` is at `f / frame_rate` seconds.
    pub frame_rate: f64,
    /// Number of frames; every segment holds exactly this many poses.
    pub frame_count: usize,
    /// The measured segments in file order.
    pub segments: Vec<SegmentTrack>,
}

impl Capture {
    /// The index of the segment called `name`.
    pub fn segment_index(&self, name: &str) -> Option<usize> {
        self.segments.iter().position(|s| s.name == name)
    }

    /// The track of the segment called `name`.
    pub fn segment(&self, name: &str) -> Option<&SegmentTrack> {
        self.segments.iter().find(|s| s.name == name)
    }

    /// [`segment`](Self::segment) for many names: a lookup built once (a BVH rig may have
    /// hundreds of segments), finding the first segment of each name as `segment` does.
    pub fn segment_finder<'a>(&'a self) -> impl Fn(&str) -> Option<&'a SegmentTrack> + Sync + 'a {
        let mut by_name: FxHashMap<&str, &SegmentTrack> =
            FxHashMap::with_capacity_and_hasher(self.segments.len(), Default::default());
        for s in &self.segments {
            by_name.entry(s.name.as_str()).or_insert(s);
        }
        move |name| by_name.get(name).copied()
    }
}

/// Farthest a coordinate of any input may lie from the origin, in metres: beyond this a
/// value is a corrupt file, not a capture (and squares of it would leave f64's range).
pub const MAX_COORDINATE_M: f64 = 1e6;
/// Lowest frame rate accepted, in frames per second (one frame in about 17 minutes).
pub const MIN_FRAME_RATE: f64 = 1e-3;
/// Highest frame rate accepted, in frames per second.
pub const MAX_FRAME_RATE: f64 = 1e6;

/// Whether `rate` (frames per second) is within what kinsynth accepts; the message says why not.
pub fn check_frame_rate(rate: f64) -> std::result::Result<(), String> {
    if rate.is_finite() && (MIN_FRAME_RATE..=MAX_FRAME_RATE).contains(&rate) {
        Ok(())
    } else {
        Err(format!(
            "frame rate {rate:e} per second is outside {MIN_FRAME_RATE:e} to {MAX_FRAME_RATE:e}: the file's timing is corrupt"
        ))
    }
}

impl Capture {
    /// Checks what every reader must guarantee before a capture is solved or written: a frame
    /// rate within range, every pose finite and within [`MAX_COORDINATE_M`] of the origin.
    /// The error names the segment and frame.
    pub fn validate(&self) -> Result<()> {
        check_frame_rate(self.frame_rate).map_err(|m| Error::input(&self.source, Location::field("frame_rate"), m))?;
        // Segments are checked in parallel; the error is the first in file order, as ever.
        use rayon::prelude::*;
        let checked: Vec<Result<()>> = self.segments.par_iter().map(|s| self.validate_track(s)).collect();
        checked.into_iter().collect::<Result<Vec<()>>>()?;
        Ok(())
    }

    /// [`Capture::validate`]'s check of one segment's poses.
    fn validate_track(&self, s: &SegmentTrack) -> Result<()> {
        for (f, pose) in s.poses.iter().enumerate() {
            let Some(p) = pose else { continue };
            let t = p.translation.vector;
            let q = p.rotation.coords;
            if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
                return Err(Error::input(
                    &self.source,
                    Location::segment(&s.name).with_frame(f),
                    "the pose holds a value that is not a finite number",
                ));
            }
            if t.amax() > MAX_COORDINATE_M {
                return Err(Error::input(
                    &self.source,
                    Location::segment(&s.name).with_frame(f),
                    format!(
                        "the position ({:e}, {:e}, {:e}) m is more than {MAX_COORDINATE_M:e} m from the origin",
                        t.x, t.y, t.z
                    ),
                ));
            }
        }
        Ok(())
    }
}
