//! Feature maps φ(s) of the context.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A fixed feature map of the context s (applied element-wise to every context dimension).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Features {
    /// φ(s) = () — no features (context-free options: the bias alone).
    None,
    /// φ(s) = (1).
    Bias,
    /// φ(s) = (s).
    Linear,
    /// φ(s) = (1, s).
    Affine,
    /// φ(s) = (1, s, s²), s² taken element-wise.
    Quadratic,
}

impl Features {
    /// Length of φ(s) for a context of dimension `context_dim`.
    #[must_use]
    pub fn dim(self, context_dim: usize) -> usize {
        match self {
            Self::None => 0,
            Self::Bias => 1,
            Self::Linear => context_dim,
            Self::Affine => 1 + context_dim,
            Self::Quadratic => 1 + 2 * context_dim,
        }
    }

    /// Whether φ(s) starts with the constant 1.
    #[must_use]
    pub fn has_bias(self) -> bool {
        matches!(self, Self::Bias | Self::Affine | Self::Quadratic)
    }

    /// Appends φ(s) to `out`.
    pub fn extend(self, context: &[f64], out: &mut Vec<f64>) {
        if self.has_bias() {
            out.push(1.0);
        }
        match self {
            Self::None | Self::Bias => {}
            Self::Linear | Self::Affine => out.extend_from_slice(context),
            Self::Quadratic => {
                out.extend_from_slice(context);
                out.extend(context.iter().map(|s| s * s));
            }
        }
    }

    /// φ(sᵢ) for every row of `contexts` (N × dim(s)): an N × dim(φ) matrix, built column by
    /// column in the order of [`Features::extend`].
    #[must_use]
    pub fn batch(self, contexts: &DMatrix<f64>) -> DMatrix<f64> {
        let (n, ds) = contexts.shape();
        let mut out = DMatrix::zeros(n, self.dim(ds));
        // Whole columns as slices (column-major storage): plain copies.
        let data = out.as_mut_slice();
        let source = contexts.as_slice();
        let mut c = 0;
        if self.has_bias() {
            data[..n].fill(1.0);
            c = 1;
        }
        match self {
            Self::None | Self::Bias => {}
            Self::Linear | Self::Affine => data[c * n..(c + ds) * n].copy_from_slice(source),
            Self::Quadratic => {
                data[c * n..(c + ds) * n].copy_from_slice(source);
                for (square, s) in data[(c + ds) * n..(c + 2 * ds) * n].iter_mut().zip(source) {
                    *square = s * s;
                }
            }
        }
        out
    }

    /// φ(s) as a new vector.
    #[must_use]
    pub fn of(self, context: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.dim(context.len()));
        self.extend(context, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [Features; 5] = [
        Features::None,
        Features::Bias,
        Features::Linear,
        Features::Affine,
        Features::Quadratic,
    ];

    #[test]
    fn batch_rows_are_the_single_features() {
        let contexts = DMatrix::from_row_slice(3, 2, &[0.5, -1.0, 2.0, 0.25, 0.0, 3.0]);
        for f in ALL {
            let m = f.batch(&contexts);
            for i in 0..3 {
                let row: Vec<f64> = contexts.row(i).iter().copied().collect();
                assert_eq!(m.row(i).iter().copied().collect::<Vec<_>>(), f.of(&row));
            }
        }
    }

    #[test]
    fn feature_values_and_dimensions() {
        let s = [0.5];
        assert_eq!(Features::None.of(&s), Vec::<f64>::new());
        assert_eq!(Features::Bias.of(&s), vec![1.0]);
        assert_eq!(Features::Linear.of(&s), vec![0.5]);
        assert_eq!(Features::Affine.of(&s), vec![1.0, 0.5]);
        assert_eq!(Features::Quadratic.of(&s), vec![1.0, 0.5, 0.25]);
        for f in ALL {
            assert_eq!(f.of(&[1.0, 2.0]).len(), f.dim(2));
        }
    }
}
