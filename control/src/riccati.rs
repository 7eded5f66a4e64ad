//! The continuous-time algebraic Riccati equation AᵀP + PA − PBR⁻¹BᵀP + Q = 0 for one input,
//! solved by the matrix sign function of the Hamiltonian. It runs once, when an LQR controller
//! is built, on fixed-size matrices: no allocation, no precomputed gains in any config file.

use nalgebra::{SMatrix, SVector};

/// The Riccati equation has no stabilizing solution (or the iteration did not converge).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NoStabilizingSolution;

macro_rules! care_solver {
    ($name:ident, $n:literal, $h:literal) => {
        /// Solve the CARE for a single-input system of this size.
        ///
        /// sign(H) = −1 on the stable invariant subspace span [I; P], so
        /// (sign(H) + I)[I; P] = 0, an overdetermined linear system for P solved by least
        /// squares. The iteration Z ← (cZ + (cZ)⁻¹)/2 with determinant scaling
        /// c = |det Z|^(−1/2N) converges quadratically. (nalgebra's determinant and inverse
        /// need concrete sizes, hence a macro rather than const generics.)
        pub fn $name(
            a: &SMatrix<f64, $n, $n>,
            b: &SVector<f64, $n>,
            q: &SMatrix<f64, $n, $n>,
            r: f64,
        ) -> Result<SMatrix<f64, $n, $n>, NoStabilizingSolution> {
            if !(r.is_finite() && r > 0.0) {
                return Err(NoStabilizingSolution);
            }
            let g = b * b.transpose() / r;
            let mut z = SMatrix::<f64, $h, $h>::zeros();
            z.fixed_view_mut::<$n, $n>(0, 0).copy_from(a);
            z.fixed_view_mut::<$n, $n>(0, $n).copy_from(&(-g));
            z.fixed_view_mut::<$n, $n>($n, 0).copy_from(&(-q));
            z.fixed_view_mut::<$n, $n>($n, $n)
                .copy_from(&(-a.transpose()));

            let mut converged = false;
            for _ in 0..100 {
                let det = z.determinant();
                if !(det.is_finite() && det != 0.0) {
                    return Err(NoStabilizingSolution);
                }
                let scale = libm::pow(det.abs(), -1.0 / $h as f64);
                let inverse = (z * scale).try_inverse().ok_or(NoStabilizingSolution)?;
                let next = (z * scale + inverse) * 0.5;
                let change = (next - z).norm();
                z = next;
                if change <= 1e-13 * z.norm() {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return Err(NoStabilizingSolution);
            }
            let identity = SMatrix::<f64, $n, $n>::identity();
            let w11 = z.fixed_view::<$n, $n>(0, 0).into_owned();
            let w12 = z.fixed_view::<$n, $n>(0, $n).into_owned();
            let w21 = z.fixed_view::<$n, $n>($n, 0).into_owned();
            let w22 = z.fixed_view::<$n, $n>($n, $n).into_owned();
            // [W12; W22 + I] P = −[W11 + I; W21], by the normal equations.
            let lhs_bottom = w22 + identity;
            let rhs_top = -(w11 + identity);
            let normal = w12.transpose() * w12 + lhs_bottom.transpose() * lhs_bottom;
            let projected = w12.transpose() * rhs_top - lhs_bottom.transpose() * w21;
            let p = normal.try_inverse().ok_or(NoStabilizingSolution)? * projected;
            let p = (p + p.transpose()) * 0.5;
            if p.iter().all(|v| v.is_finite()) {
                Ok(p)
            } else {
                Err(NoStabilizingSolution)
            }
        }
    };
}

care_solver!(solve_care_4, 4, 8);
care_solver!(solve_care_2, 2, 4);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_integrator_matches_the_closed_form() {
        // ẍ = u, Q = I, R = 1: P = [[√3, 1], [1, √3]].
        let a = SMatrix::<f64, 2, 2>::new(0.0, 1.0, 0.0, 0.0);
        let b = SVector::<f64, 2>::new(0.0, 1.0);
        let q = SMatrix::<f64, 2, 2>::identity();
        let p = solve_care_2(&a, &b, &q, 1.0).unwrap();
        let s3 = 3f64.sqrt();
        assert!((p[(0, 0)] - s3).abs() < 1e-10);
        assert!((p[(0, 1)] - 1.0).abs() < 1e-10);
        assert!((p[(1, 1)] - s3).abs() < 1e-10);
    }
}
