//! The in-memory capture: named segments, each with one optional rigid pose per frame.

use nalgebra::Isometry3;
use std::path::PathBuf;

/// One measured body segment: its pose in world (Y-up, metres) in every frame, `None` where
/// the segment was not measured. A pose maps segment-local coordinates to world.
#[derive(Debug, Clone)]
pub struct SegmentTrack {
    pub name: String,
    pub poses: Vec<Option<Isometry3<f64>>>,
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
}
