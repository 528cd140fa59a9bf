//! The behavior transition table (the supervisor's module docs draw it as a matrix).

use crate::behavior::BehaviorKind;

/// Is `from → to` allowed while armed? `Err` carries the reason. This is THE transition table
/// (see the module docs for it as a matrix).
pub const fn transition_rule(from: BehaviorKind, to: BehaviorKind) -> Result<(), &'static str> {
    use BehaviorKind::*;
    match (from, to) {
        // Idempotent.
        (Sit, Sit) | (Stand, Stand) | (ReactiveStand, ReactiveStand) => Ok(()),
        (Walk, Walk) | (ReactiveWalk, ReactiveWalk) => Ok(()),
        // Out of sit only into the open-loop stand: it lifts the body from the belly.
        (Sit, Stand) => Ok(()),
        (Sit, ReactiveStand) => Err("reactive_stand starts from a standing robot: stand first"),
        (Sit, Walk) | (Sit, ReactiveWalk) => {
            Err("walking starts from a standing robot: stand first")
        }
        // Between the standing behaviors, and down to sit.
        (Stand, Sit) | (ReactiveStand, Sit) => Ok(()),
        (Stand, ReactiveStand) | (ReactiveStand, Stand) => Ok(()),
        // Walks start from a standing behavior …
        (Stand, Walk) | (Stand, ReactiveWalk) => Ok(()),
        (ReactiveStand, Walk) | (ReactiveStand, ReactiveWalk) => Ok(()),
        // … switch between each other, and stop into a standing behavior.
        (Walk, ReactiveWalk) | (ReactiveWalk, Walk) => Ok(()),
        (Walk, Stand) | (Walk, ReactiveStand) => Ok(()),
        (ReactiveWalk, Stand) | (ReactiveWalk, ReactiveStand) => Ok(()),
        // Sitting down mid-stride drops the body on legs at arbitrary angles.
        (Walk, Sit) | (ReactiveWalk, Sit) => Err("stop walking first (stand or pause), then sit"),
    }
}
