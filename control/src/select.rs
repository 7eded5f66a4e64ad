//! Choosing a controller by name at run time, without allocation or dynamic dispatch.

use core::fmt;
use core::str::FromStr;

use crate::ahsmc::Ahsmc;
use crate::controller::{ControlOutput, Controller};
use crate::gains::GainSet;
use crate::hsmc::{ControllerBuildError, Hsmc, SurfacePolicy};
use crate::lqr::Lqr;
use crate::model::State;
use crate::reference::Reference;
use crate::robot::RobotParams;

/// The three shipped control laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControllerKind {
    Ahsmc,
    Hsmc,
    Lqr,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Ahsmc,
        ControllerKind::Hsmc,
        ControllerKind::Lqr,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Ahsmc => "ahsmc",
            ControllerKind::Hsmc => "hsmc",
            ControllerKind::Lqr => "lqr",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is none of "ahsmc", "hsmc", "lqr".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownControllerError;

impl fmt::Display for UnknownControllerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("unknown controller; allowed ahsmc, hsmc, lqr")
    }
}

impl FromStr for ControllerKind {
    type Err = UnknownControllerError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ahsmc" => Ok(ControllerKind::Ahsmc),
            "hsmc" => Ok(ControllerKind::Hsmc),
            "lqr" => Ok(ControllerKind::Lqr),
            _ => Err(UnknownControllerError),
        }
    }
}

/// One of the three controllers, dispatched by `match` (no vtable, no box).
// AHSMC carries its RBF networks inline (about 21 KiB) on purpose: boxing would allocate, and
// the enum is built once and kept for the whole run.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum AnyController {
    Ahsmc(Ahsmc),
    Hsmc(Hsmc),
    Lqr(Lqr),
}

impl AnyController {
    /// Build `kind` for the nominal `robot` from a gains file's contents.
    pub fn build(
        kind: ControllerKind,
        robot: RobotParams,
        gains: &GainSet,
    ) -> Result<Self, ControllerBuildError> {
        let policy = if gains.allow_unstable_surface {
            SurfacePolicy::AllowUnstable
        } else {
            SurfacePolicy::RequireStable
        };
        Ok(match kind {
            ControllerKind::Ahsmc => {
                AnyController::Ahsmc(Ahsmc::new(robot, gains.ahsmc, gains.i_max_a, policy)?)
            }
            ControllerKind::Hsmc => {
                AnyController::Hsmc(Hsmc::new(robot, gains.hsmc, gains.i_max_a, policy)?)
            }
            ControllerKind::Lqr => AnyController::Lqr(Lqr::new(robot, gains.lqr, gains.i_max_a)?),
        })
    }

    pub fn kind(&self) -> ControllerKind {
        match self {
            AnyController::Ahsmc(_) => ControllerKind::Ahsmc,
            AnyController::Hsmc(_) => ControllerKind::Hsmc,
            AnyController::Lqr(_) => ControllerKind::Lqr,
        }
    }
}

impl Controller for AnyController {
    #[inline]
    fn step(&mut self, state: &State, reference: &Reference, dt: f64) -> ControlOutput {
        match self {
            AnyController::Ahsmc(c) => c.step(state, reference, dt),
            AnyController::Hsmc(c) => c.step(state, reference, dt),
            AnyController::Lqr(c) => c.step(state, reference, dt),
        }
    }

    fn reset(&mut self) {
        match self {
            AnyController::Ahsmc(c) => c.reset(),
            AnyController::Hsmc(c) => c.reset(),
            AnyController::Lqr(c) => c.reset(),
        }
    }

    fn name(&self) -> &'static str {
        self.kind().name()
    }
}
