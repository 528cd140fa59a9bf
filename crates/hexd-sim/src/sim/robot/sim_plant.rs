//! The body plant the simulated axes drive: the quasi-static or the dynamic one (`sim.plant`),
//! behind one interface.

use super::*;

/// The body plant the simulated axes drive (`sim.plant`).
pub enum SimPlant {
    /// Static equilibrium each plant step; the axes integrate their own hips under its loads.
    QuasiStatic(Box<Plant>),
    /// Rigid-body dynamics; the physics integrates the hips under the axes' torques.
    Dynamic(Box<DynamicPlant>),
}

impl SimPlant {
    /// Build the plant `cfg.sim.plant` names, sitting on `terrain`.
    pub fn new(cfg: &Config, terrain: Terrain) -> SimPlant {
        match cfg.sim.plant {
            PlantKind::QuasiStatic => SimPlant::QuasiStatic(Box::new(Plant::new(cfg, terrain))),
            PlantKind::Dynamic => SimPlant::Dynamic(Box::new(DynamicPlant::new(cfg, terrain))),
        }
    }

    pub fn kind(&self) -> PlantKind {
        match self {
            SimPlant::QuasiStatic(_) => PlantKind::QuasiStatic,
            SimPlant::Dynamic(_) => PlantKind::Dynamic,
        }
    }

    /// The last reported state (the same fields for both plants).
    pub fn state(&self) -> &PlantState {
        match self {
            SimPlant::QuasiStatic(p) => p.state(),
            SimPlant::Dynamic(p) => p.state(),
        }
    }

    pub fn terrain(&self) -> &Terrain {
        match self {
            SimPlant::QuasiStatic(p) => p.terrain(),
            SimPlant::Dynamic(p) => p.terrain(),
        }
    }

    /// The body has tipped over: its belly no longer faces down (roll or pitch past 90°).
    /// hexd has no self-righting behavior; an operator has to turn the robot over.
    pub fn tipped_over(&self) -> bool {
        let [roll, pitch, _] = self.state().body_rpy_rad;
        roll.cos() * pitch.cos() < 0.0
    }

    /// The operator's hand: set a tipped-over robot down on its belly where it lies (both
    /// plants).
    pub fn right_on_belly(&mut self) {
        match self {
            SimPlant::QuasiStatic(p) => p.right_on_belly(),
            SimPlant::Dynamic(p) => p.right_on_belly(),
        }
    }

    /// Fault injection: an external force on the body centre for `duration_s`.
    pub fn push_body(&mut self, force_world_n: nalgebra::Vector3<f64>, duration_s: f64) {
        match self {
            SimPlant::QuasiStatic(p) => p.push_body(force_world_n, duration_s),
            SimPlant::Dynamic(p) => p.push_body(force_world_n, duration_s),
        }
    }

    /// Fault injection: the toe/belly–ground friction coefficient.
    pub fn set_friction(&mut self, mu: f64) {
        match self {
            SimPlant::QuasiStatic(p) => p.set_friction(mu),
            SimPlant::Dynamic(p) => p.set_friction(mu),
        }
    }

    pub fn quasi_static(&self) -> Option<&Plant> {
        match self {
            SimPlant::QuasiStatic(p) => Some(p),
            SimPlant::Dynamic(_) => None,
        }
    }

    pub fn dynamic(&self) -> Option<&DynamicPlant> {
        match self {
            SimPlant::Dynamic(p) => Some(p),
            SimPlant::QuasiStatic(_) => None,
        }
    }
}
