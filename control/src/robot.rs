//! The robot's physical parameters, named by the paper's symbols.

/// Physical parameters of the robot (the paper's symbols, SI units).
///
/// The defaults are the paper's values with its dropped decimal points restored (it prints
/// m_B = 116 kg, m_W = 11.4 kg and J = 16.25 kg·m², which cannot go with inertias of 0.2 kg·m²),
/// the disk formulas J = m_W r²/2 and K = m_W r²/4, and K_m and cα, which the paper omits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotParams {
    /// Body (pendulum) mass m_B, kg.
    pub m_b: f64,
    /// Mass of one wheel m_W, kg.
    pub m_w: f64,
    /// Wheel radius r, m.
    pub r: f64,
    /// Distance from the wheel axle to the body's centre of mass l, m.
    pub l: f64,
    /// Distance between the two wheels d, m.
    pub d: f64,
    /// Body moment of inertia about its x axis I1 (roll), kg·m².
    pub i1: f64,
    /// Body moment of inertia about the wheel axle I2 (pitch), kg·m².
    pub i2: f64,
    /// Body moment of inertia about the vertical axis I3 (yaw), kg·m².
    pub i3: f64,
    /// Wheel moment of inertia about its axle J, kg·m².
    pub j: f64,
    /// Wheel moment of inertia about a diameter K, kg·m².
    pub k: f64,
    /// Motor torque constant K_m (wheel torque per ampere), N·m/A.
    pub k_m: f64,
    /// Viscous friction coefficient of the wheel bearings cα, N·m·s/rad.
    pub c_alpha: f64,
    /// Gravitational acceleration g, m/s².
    pub g: f64,
}

impl RobotParams {
    /// The default robot (config/robot.toml ships the same numbers).
    pub const fn paper_default() -> Self {
        let m_w = 1.14;
        let r = 0.1;
        Self {
            m_b: 11.6,
            m_w,
            r,
            l: 0.23,
            d: 0.19,
            i1: 0.26,
            i2: 0.165,
            i3: 0.2,
            j: m_w * r * r / 2.0,
            k: m_w * r * r / 4.0,
            k_m: 1.0,
            c_alpha: 0.01,
            g: 9.81,
        }
    }

    /// Every parameter with its key, in the file's order; the loaders and error messages use it.
    pub fn named_values(&self) -> [(&'static str, f64); 13] {
        [
            ("m_b", self.m_b),
            ("m_w", self.m_w),
            ("r", self.r),
            ("l", self.l),
            ("d", self.d),
            ("i1", self.i1),
            ("i2", self.i2),
            ("i3", self.i3),
            ("j", self.j),
            ("k", self.k),
            ("k_m", self.k_m),
            ("c_alpha", self.c_alpha),
            ("g", self.g),
        ]
    }

    /// The first parameter that is not finite and positive, if any. The model divides by r,
    /// the mass-matrix determinant and m33, so a zero or negative value is never meaningful.
    /// (`c_alpha` = 0 is allowed here for the energy-conservation check of the model, but the
    /// file loader demands it be positive like the rest.)
    pub fn first_invalid(&self) -> Option<(&'static str, f64)> {
        self.named_values().into_iter().find(|&(key, value)| {
            let allowed_zero = key == "c_alpha";
            !(value.is_finite() && (value > 0.0 || (allowed_zero && value == 0.0)))
        })
    }
}

impl Default for RobotParams {
    fn default() -> Self {
        Self::paper_default()
    }
}
