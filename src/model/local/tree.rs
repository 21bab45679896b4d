//! The kd-tree of stored states behind [`super::WeightedModel`] and the workaround for
//! kiddo's fixed buckets (see the parent module doc): one tree type per state dimension and
//! the fixed rotation `R` the tree's points are expressed in.

use std::num::NonZeroUsize;

use kiddo::{MutableKdTree, SquaredEuclidean};
use nalgebra::DMatrix;

use crate::system::MAX_STATE;

macro_rules! state_trees {
    ($($variant:ident => $k:literal),* $(,)?) => {
        /// A kiddo tree of the (rotated) states; one variant per supported state dimension
        /// `2D`, because kiddo's dimension is a const generic. Items are group ids.
        #[derive(Debug)]
        pub(super) enum StateTree {
            $($variant(MutableKdTree<f64, $k>),)*
        }

        impl StateTree {
            /// Balanced bulk build of `points` (`n` per point), items `0..len`. `None` if
            /// `n` is unsupported or kiddo refuses the data.
            pub(super) fn build(n: usize, points: &[f64]) -> Option<Self> {
                match n {
                    $($k => {
                        let pts: Vec<[f64; $k]> = points.chunks_exact($k).map(to_array::<$k>).collect();
                        MutableKdTree::<f64, $k>::new_from_slice(&pts).ok().map(StateTree::$variant)
                    })*
                    _ => None,
                }
            }

            pub(super) fn empty(n: usize) -> Option<Self> {
                match n {
                    $($k => Some(StateTree::$variant(MutableKdTree::<f64, $k>::default())),)*
                    _ => None,
                }
            }

            /// Inserts one point; `false` when kiddo cannot place it (see the module doc).
            pub(super) fn add(&mut self, point: &[f64], item: u32) -> bool {
                match self {
                    $(StateTree::$variant(t) => t.add(&to_array::<$k>(point), item).is_ok(),)*
                }
            }

            pub(super) fn size(&self) -> usize {
                match self {
                    $(StateTree::$variant(t) => t.size(),)*
                }
            }

            /// Items of the `m ≥ 1` nearest points, unordered.
            pub(super) fn nearest(&self, query: &[f64], m: NonZeroUsize, out: &mut Vec<usize>) {
                match self {
                    $(StateTree::$variant(t) => {
                        let q = to_array::<$k>(query);
                        let found = t.query(&q).nearest_n::<SquaredEuclidean<f64>>(m).unsorted().execute();
                        out.extend(found.iter().map(|r| r.item as usize));
                    })*
                }
            }

            /// Items of every point within Euclidean distance `radius`.
            #[cfg(test)]
            pub(super) fn within(&self, query: &[f64], radius: f64, out: &mut Vec<usize>) {
                match self {
                    $(StateTree::$variant(t) => {
                        let q = to_array::<$k>(query);
                        let found = t.query(&q).within::<SquaredEuclidean<f64>>(radius * radius).execute();
                        out.extend(found.iter().map(|r| r.item as usize));
                    })*
                }
            }
        }
    };
}

state_trees!(D1 => 2, D2 => 4, D3 => 6, D4 => 8, D5 => 10, D6 => 12, D7 => 14, D8 => 16);

#[inline]
fn to_array<const K: usize>(v: &[f64]) -> [f64; K] {
    let mut a = [0.0; K];
    a.copy_from_slice(&v[..K]);
    a
}

/// A fixed orthogonal `R = (I − S)(I + S)⁻¹` (Cayley transform) of a small skew-symmetric
/// `S` with generic entries (golden-ratio sequence, |S_ij| ≤ 0.05): every tree axis mixes
/// every state coordinate, so exact ties on a tree axis need exact equality of a generic
/// linear combination. Small, because a tree rotated far from the data's own axes answers
/// queries measurably slower (≈ 40 % for a Householder reflection on uniform data).
pub(super) fn tree_rotation(n: usize) -> [f64; MAX_STATE * MAX_STATE] {
    let mut s = DMatrix::<f64>::zeros(n, n);
    let mut k = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            k += 1.0;
            let v = 0.1 * ((k * 0.618_033_988_749_895f64).fract() - 0.5);
            s[(i, j)] = v;
            s[(j, i)] = -v;
        }
    }
    let eye = DMatrix::<f64>::identity(n, n);
    // I + S is always invertible (eigenvalues 1 + iλ); identity would only lose the tie
    // protection, never correctness.
    let r = (&eye + &s).lu().solve(&(&eye - &s)).unwrap_or(eye);
    let mut out = [0.0; MAX_STATE * MAX_STATE];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = r[(i, j)];
        }
    }
    out
}
