//! Readers that turn an input file into a [`Capture`](crate::Capture).

pub mod pose_json;

use crate::{Capture, Result};
use std::path::Path;

/// Reads any supported capture file, chosen by its extension.
pub fn read_capture(path: &Path) -> Result<Capture> {
    pose_json::read(path)
}
