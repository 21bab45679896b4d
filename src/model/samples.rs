//! The unit a learner absorbs (thesis §3.1.1): observed transitions `x = [y; u] → ẏ`, with
//! `ẏ = (y_{k+1} − y_k) / dt`, stored in one flat buffer.

/// Regression samples `x = [y; u] → ẏ`, one row of `2D + D + 2D` f64 per sample, stored flat.
///
/// Row `i` is `[y_i (2D), u_i (D), ẏ_i (2D)]`. The `Default` buffer is empty with `D = 0`; it
/// takes the dimension of the first buffer [`append`](Self::append)ed to it, so it can collect
/// the output of several producers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    dof: usize,
    data: Vec<f64>,
}

/// One sample of a [`Samples`] buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleRef<'a> {
    /// State `y_k` (2D).
    pub y: &'a [f64],
    /// Applied control `u_k` (D).
    pub u: &'a [f64],
    /// Finite-difference state derivative `(y_{k+1} − y_k) / dt` (2D).
    pub ydot: &'a [f64],
}

impl Samples {
    /// An empty buffer for `dof` degrees of freedom.
    pub fn new(dof: usize) -> Self {
        Self { dof, data: Vec::new() }
    }

    /// An empty buffer with room for `samples` samples.
    pub fn with_capacity(dof: usize, samples: usize) -> Self {
        Self { dof, data: Vec::with_capacity(samples * 5 * dof) }
    }

    /// Degrees of freedom `D`.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Length of one row, `5D`.
    #[inline]
    fn row(&self) -> usize {
        5 * self.dof
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.row()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Appends one sample (lengths 2D, D, 2D; panics only on a length mismatch = a bug of the caller)
    pub fn push(&mut self, y: &[f64], u: &[f64], ydot: &[f64]) {
        let (n, d) = (2 * self.dof, self.dof);
        assert!(
            y.len() == n && u.len() == d && ydot.len() == n,
            "sample of lengths ({}, {}, {}) pushed to a buffer of D = {d}",
            y.len(),
            u.len(),
            ydot.len()
        );
        self.data.extend_from_slice(y);
        self.data.extend_from_slice(u);
        self.data.extend_from_slice(ydot);
    }

    /// Appends every sample of `other`; `other.dof()` must equal `self.dof()` (panics
    /// otherwise). Appending an empty buffer is a no-op, and an empty `D = 0` buffer (the
    /// `Default`) takes `other`'s `D`.
    pub fn append(&mut self, other: &Samples) {
        if other.data.is_empty() {
            return;
        }
        if self.dof == 0 && self.data.is_empty() {
            self.dof = other.dof;
        }
        assert_eq!(self.dof, other.dof, "appending samples of another dimension");
        self.data.extend_from_slice(&other.data);
    }

    /// Sample `i` (panics if `i >= len()`).
    pub fn get(&self, i: usize) -> SampleRef<'_> {
        let row = self.row();
        split(self.dof, &self.data[i * row..(i + 1) * row])
    }

    /// Every sample, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = SampleRef<'_>> + '_ {
        let dof = self.dof;
        // `max(1)`: with D = 0 the buffer is empty and the chunk size is irrelevant.
        self.data.chunks_exact(self.row().max(1)).map(move |r| split(dof, r))
    }
}

/// Test helpers.
#[cfg(test)]
impl Samples {
    /// A copy of the samples `range`.
    pub(crate) fn slice(&self, range: std::ops::Range<usize>) -> Samples {
        let row = self.row();
        Samples { dof: self.dof, data: self.data[range.start * row..range.end * row].to_vec() }
    }

    /// `(y, u, ẏ)` of sample `i`, mutable.
    pub(crate) fn get_mut(&mut self, i: usize) -> (&mut [f64], &mut [f64], &mut [f64]) {
        let (n, row) = (2 * self.dof, self.row());
        let (y, rest) = self.data[i * row..(i + 1) * row].split_at_mut(n);
        let (u, ydot) = rest.split_at_mut(self.dof);
        (y, u, ydot)
    }
}

#[inline]
fn split(dof: usize, row: &[f64]) -> SampleRef<'_> {
    let (y, rest) = row.split_at(2 * dof);
    let (u, ydot) = rest.split_at(dof);
    SampleRef { y, u, ydot }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip() {
        let mut s = Samples::with_capacity(1, 2);
        assert!(s.is_empty() && s.iter().len() == 0 && s.dof() == 1);
        assert_eq!(s.len(), 0);
        s.push(&[1.0, 2.0], &[3.0], &[4.0, 5.0]);
        s.push(&[6.0, 7.0], &[8.0], &[9.0, 10.0]);
        assert_eq!(s.len(), 2);
        assert_eq!(s.get(1), SampleRef { y: &[6.0, 7.0], u: &[8.0], ydot: &[9.0, 10.0] });
        let all: Vec<_> = s.iter().collect();
        assert_eq!(s.iter().len(), 2);
        assert_eq!(all[0], SampleRef { y: &[1.0, 2.0], u: &[3.0], ydot: &[4.0, 5.0] });
        let mut t = Samples::new(1);
        t.append(&s);
        t.append(&s);
        assert_eq!(t.len(), 4);
        assert_eq!(t.get(3), s.get(1));
    }

    #[test]
    fn default_adopts_the_first_appended_dimension() {
        let mut s = Samples::new(2);
        s.push(&[0.0; 4], &[1.0; 2], &[2.0; 4]);
        let mut acc = Samples::default();
        assert_eq!((acc.len(), acc.iter().len()), (0, 0));
        acc.append(&s);
        assert_eq!((acc.dof(), acc.len()), (2, 1));
        assert_eq!(acc, s);
        acc.append(&Samples::default());
        acc.append(&Samples::new(3));
        assert_eq!(acc, s);
    }

    #[test]
    #[should_panic(expected = "pushed to a buffer of D = 1")]
    fn push_of_wrong_length_panics() {
        Samples::new(1).push(&[0.0; 2], &[], &[0.0; 2]);
    }

    #[test]
    #[should_panic(expected = "another dimension")]
    fn append_of_other_dimension_panics() {
        let mut s = Samples::new(1);
        s.push(&[0.0; 2], &[0.0], &[0.0; 2]);
        Samples::new(2).append(&s);
    }
}
