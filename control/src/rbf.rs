//! The normalized Gaussian RBF layer (the paper's eq. 31) with a fixed capacity, so that a
//! network of any size up to `CAP` nodes costs no allocation and a constant time per step.

use crate::gains::RbfLayout;

/// Why a layout cannot be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RbfLayoutError {
    TooManyNodes {
        requested: usize,
        capacity: usize,
    },
    NoNodes,
    /// hi_j must exceed lo_j: the width of dimension j is hi_j − lo_j.
    EmptyRange {
        dimension: usize,
        lo: f64,
        hi: f64,
    },
    InvalidWidthFactor {
        b: f64,
    },
}

/// A normalized Gaussian RBF layer on z = [x, θ, ψ, ẋ, θ̇, ψ̇].
#[derive(Debug, Clone)]
pub struct RbfNetwork<const CAP: usize> {
    centers: [[f64; 6]; CAP],
    inverse_widths: [f64; 6],
    inverse_b_squared: f64,
    nodes: usize,
}

impl<const CAP: usize> RbfNetwork<CAP> {
    /// Place `layout.nodes` centres on the diagonal grid c_ij = lo_j + (hi_j − lo_j)·i/(l − 1).
    pub fn new(layout: &RbfLayout) -> Result<Self, RbfLayoutError> {
        if layout.nodes == 0 {
            return Err(RbfLayoutError::NoNodes);
        }
        if layout.nodes > CAP {
            return Err(RbfLayoutError::TooManyNodes {
                requested: layout.nodes,
                capacity: CAP,
            });
        }
        if !(layout.b.is_finite() && layout.b > 0.0) {
            return Err(RbfLayoutError::InvalidWidthFactor { b: layout.b });
        }
        let mut inverse_widths = [0.0; 6];
        for j in 0..6 {
            let (lo, hi) = (layout.lo[j], layout.hi[j]);
            if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                return Err(RbfLayoutError::EmptyRange {
                    dimension: j,
                    lo,
                    hi,
                });
            }
            inverse_widths[j] = 1.0 / (hi - lo);
        }
        let mut centers = [[0.0; 6]; CAP];
        for (i, center) in centers.iter_mut().take(layout.nodes).enumerate() {
            // A single node sits in the middle of the grid.
            let fraction = if layout.nodes == 1 {
                0.5
            } else {
                i as f64 / (layout.nodes - 1) as f64
            };
            for j in 0..6 {
                center[j] = layout.lo[j] + (layout.hi[j] - layout.lo[j]) * fraction;
            }
        }
        Ok(RbfNetwork {
            centers,
            inverse_widths,
            inverse_b_squared: 1.0 / (layout.b * layout.b),
            nodes: layout.nodes,
        })
    }

    /// Number of active nodes l.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// h_i = a_i / Σ_k a_k with a_i = exp(−Σ_j ((z_j − c_ij)/w_j)² / b²), written to `h[..l]`.
    /// The largest exponent is subtracted before exp: far from every centre all a_i would
    /// underflow to 0 and the ratio to 0/0, while the shifted ratio is exact.
    pub fn activations(&self, z: &[f64; 6], h: &mut [f64; CAP]) {
        let mut largest = f64::NEG_INFINITY;
        for (center, out) in self.centers.iter().zip(h.iter_mut()).take(self.nodes) {
            let mut distance = 0.0;
            for j in 0..6 {
                let scaled = (z[j] - center[j]) * self.inverse_widths[j];
                distance += scaled * scaled;
            }
            let exponent = -distance * self.inverse_b_squared;
            *out = exponent;
            largest = largest.max(exponent);
        }
        let mut sum = 0.0;
        for out in h.iter_mut().take(self.nodes) {
            *out = libm::exp(*out - largest);
            sum += *out;
        }
        // sum ≥ 1 (the largest term is exp(0)), so the division is safe for finite z.
        let inverse_sum = 1.0 / sum;
        for out in h.iter_mut().take(self.nodes) {
            *out *= inverse_sum;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_sum_to_one_even_far_from_every_centre() {
        let net = RbfNetwork::<16>::new(&RbfLayout::DEFAULT).unwrap();
        let mut h = [0.0; 16];
        for z in [[0.0; 6], [1e3, -1e3, 50.0, 0.0, 0.0, 9.0]] {
            net.activations(&z, &mut h);
            let sum: f64 = h[..net.nodes()].iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "{sum}");
            assert!(h[..net.nodes()].iter().all(|v| v.is_finite() && *v >= 0.0));
        }
    }

    #[test]
    fn the_nearest_centre_dominates() {
        let net = RbfNetwork::<16>::new(&RbfLayout::DEFAULT).unwrap();
        let mut h = [0.0; 16];
        let lo = RbfLayout::DEFAULT.lo;
        net.activations(&lo, &mut h);
        let argmax = (0..net.nodes())
            .max_by(|&a, &b| h[a].total_cmp(&h[b]))
            .unwrap();
        assert_eq!(argmax, 0);
    }

    #[test]
    fn layouts_outside_capacity_or_empty_are_refused() {
        let mut layout = RbfLayout::DEFAULT;
        layout.nodes = 17;
        assert!(matches!(
            RbfNetwork::<16>::new(&layout),
            Err(RbfLayoutError::TooManyNodes { requested: 17, .. })
        ));
        layout.nodes = 15;
        layout.hi[3] = layout.lo[3];
        assert!(matches!(
            RbfNetwork::<16>::new(&layout),
            Err(RbfLayoutError::EmptyRange { dimension: 3, .. })
        ));
    }
}
