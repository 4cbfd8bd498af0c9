//! Per-frame flags at one bit a frame: which frames of a capture a segment was measured in,
//! used in or left out of, for captures of any length.

/// A flag for each of `len` frames, packed 64 to a word.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameSet {
    words: Vec<u64>,
    len: usize,
}

impl FrameSet {
    /// `len` frames, none set.
    pub fn new(len: usize) -> FrameSet {
        FrameSet { words: vec![0; len.div_ceil(64)], len }
    }

    /// No frames yet, with room for `len` before it grows.
    pub fn with_capacity(len: usize) -> FrameSet {
        FrameSet { words: Vec::with_capacity(len.div_ceil(64)), len: 0 }
    }

    /// The number of frames (set or not).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no frames at all.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether frame `f` is set; `f` must be below [`FrameSet::len`] (checked in debug
    /// builds; past the last word it panics, within it the answer is `false`).
    #[inline]
    pub fn get(&self, f: usize) -> bool {
        debug_assert!(f < self.len, "frame {f} of a set of {} frames", self.len);
        self.words[f / 64] >> (f % 64) & 1 == 1
    }

    /// Sets frame `f` to `value`. Panics when `f` is not below [`FrameSet::len`].
    #[inline]
    pub fn set(&mut self, f: usize, value: bool) {
        assert!(f < self.len, "frame {f} of a set of {} frames", self.len);
        let bit = 1u64 << (f % 64);
        if value {
            self.words[f / 64] |= bit;
        } else {
            self.words[f / 64] &= !bit;
        }
    }

    /// Adds one frame at the end.
    pub fn push(&mut self, value: bool) {
        if self.len.is_multiple_of(64) {
            self.words.push(0);
        }
        if let Some(last) = self.words.last_mut() {
            *last |= u64::from(value) << (self.len % 64);
        }
        self.len += 1;
    }

    /// Keeps the frames set in both (sets of the same length).
    pub fn and(&mut self, other: &FrameSet) {
        assert_eq!(self.len, other.len, "sets of different lengths");
        self.words.iter_mut().zip(&other.words).for_each(|(a, b)| *a &= b);
    }

    /// Adds the frames set in `other` (a set of the same length).
    pub fn or(&mut self, other: &FrameSet) {
        assert_eq!(self.len, other.len, "sets of different lengths");
        self.words.iter_mut().zip(&other.words).for_each(|(a, b)| *a |= b);
    }

    /// The frames not set.
    pub fn not(&self) -> FrameSet {
        let mut out = FrameSet { words: self.words.iter().map(|w| !w).collect(), len: self.len };
        // Bits past the last frame stay clear.
        if let (Some(last), r) = (out.words.last_mut(), self.len % 64)
            && r != 0
        {
            *last &= (1u64 << r) - 1;
        }
        out
    }

    /// Adds `other`'s frames at the end.
    pub fn extend_from(&mut self, other: &FrameSet) {
        self.words.reserve(other.words.len());
        for f in 0..other.len {
            self.push(other.get(f));
        }
    }

    /// Each frame's flag, in order.
    pub fn iter(&self) -> impl Iterator<Item = bool> + '_ {
        (0..self.len).map(|f| self.get(f))
    }

    /// The frames that are set, in order.
    pub fn frames(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(w, &word)| {
            let mut rest = word;
            std::iter::from_fn(move || {
                (rest != 0).then(|| {
                    let b = rest.trailing_zeros() as usize;
                    rest &= rest - 1;
                    w * 64 + b
                })
            })
        })
    }

    /// How many frames are set.
    pub fn count(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// The last set frame before frame `f`.
    pub fn last_before(&self, f: usize) -> Option<usize> {
        let end = f.min(self.len);
        if end == 0 {
            return None;
        }
        let (mut w, b) = ((end - 1) / 64, (end - 1) % 64);
        let mut word = self.words[w] & (u64::MAX >> (63 - b));
        loop {
            if word != 0 {
                return Some(w * 64 + 63 - word.leading_zeros() as usize);
            }
            if w == 0 {
                return None;
            }
            w -= 1;
            word = self.words[w];
        }
    }

    /// The first set frame at or after frame `f`.
    pub fn first_from(&self, f: usize) -> Option<usize> {
        if f >= self.len {
            return None;
        }
        let mut w = f / 64;
        // Bits past the last frame are never set.
        let mut word = self.words[w] & (u64::MAX << (f % 64));
        loop {
            if word != 0 {
                return Some(w * 64 + word.trailing_zeros() as usize);
            }
            w += 1;
            word = *self.words.get(w)?;
        }
    }

    /// Whether any frame is set.
    pub fn any(&self) -> bool {
        self.words.iter().any(|&w| w != 0)
    }
}

/// The frame of `sorted` (ascending) nearest to `f`, the earlier one on a tie; `None` when
/// `sorted` is empty.
pub fn nearest(sorted: &[usize], f: usize) -> Option<usize> {
    let k = sorted.partition_point(|&g| g < f);
    match (k.checked_sub(1).map(|i| sorted[i]), sorted.get(k)) {
        (Some(a), Some(&b)) => Some(if f - a <= b - f { a } else { b }),
        (Some(a), None) => Some(a),
        (None, b) => b.copied(),
    }
}

impl FromIterator<bool> for FrameSet {
    fn from_iter<I: IntoIterator<Item = bool>>(iter: I) -> FrameSet {
        let iter = iter.into_iter();
        let mut set = FrameSet::with_capacity(iter.size_hint().0);
        for v in iter {
            set.push(v);
        }
        set
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_takes_the_earlier_frame_on_a_tie() {
        let solved = [2, 6, 9];
        let got: Vec<Option<usize>> = (0..12).map(|f| nearest(&solved, f)).collect();
        let want = [2, 2, 2, 2, 2, 6, 6, 6, 9, 9, 9, 9].map(Some);
        assert_eq!(got, want);
        assert_eq!(nearest(&[], 3), None);
    }

    #[test]
    fn flags_round_trip_across_word_boundaries() {
        let want: Vec<bool> = (0..200).map(|f| f % 3 == 0 || f == 63 || f == 64 || f == 199).collect();
        let set: FrameSet = want.iter().copied().collect();
        assert_eq!(set.len(), 200);
        assert_eq!(set.iter().collect::<Vec<bool>>(), want);
        let frames: Vec<usize> = set.frames().collect();
        assert_eq!(frames, (0..200).filter(|&f| want[f]).collect::<Vec<usize>>());
        assert_eq!(set.count(), frames.len());
        let mut joined = FrameSet::new(5);
        joined.set(4, true);
        joined.extend_from(&set);
        assert_eq!(joined.len(), 205);
        assert!(joined.get(4) && joined.get(5) && !joined.get(6) && joined.get(5 + 199));
        joined.set(4, false);
        assert!(!joined.get(4));
        assert!(!FrameSet::new(70).any());
        // The nearest set frames on either side, across words and at the ends.
        for f in 0..=201 {
            let before = (0..f.min(200)).rev().find(|&g| want[g]);
            let from = (f..200).find(|&g| want[g]);
            assert_eq!(set.last_before(f), before, "before {f}");
            assert_eq!(set.first_from(f), from, "from {f}");
        }
        let mut both = set.clone();
        both.and(&set.not());
        assert!(!both.any());
        let mut all = set.not();
        all.or(&set);
        assert_eq!(all.count(), 200);
        let empty = FrameSet::new(130);
        assert_eq!((empty.last_before(130), empty.first_from(0)), (None, None));
    }
}
