//! What the axis manager sends: the axes' configuration and gains, arming and disarming,
//! raw frames, position targets and current limits.

use crate::drive::codec::{AxisState, ControlMode, InputMode, Message};
use crate::drive::error::DriveError;
use crate::drive::frame::CanFrame;
use hexd_core::config::LEG_COUNT;

use super::{MotorBus, Returned};

impl MotorBus {
    /// Configure every axis as the robot needs it: clear errors, POSITION control with
    /// PASSTHROUGH input, position and velocity gains, velocity and current limits.
    pub fn setup(&mut self) -> Result<(), DriveError> {
        let mut first = Ok(());
        for leg in 0..LEG_COUNT {
            let r = self.setup_axis(leg);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    /// [`MotorBus::setup`] for one axis: clear its errors, then [`MotorBus::configure_axis`].
    pub fn setup_axis(&mut self, leg: usize) -> Result<(), DriveError> {
        let cleared = self.clear_errors(leg);
        let configured = self.configure_axis(leg);
        cleared.and(configured)
    }

    /// Controller mode, gains and limits for one axis, leaving its errors as they are — for an
    /// axis that came back after an outage: rebooted without saved settings it runs on firmware
    /// defaults such as vel_limit 2 turn/s, while the error it may report is for the operator to
    /// see (disarming clears it).
    pub fn configure_axis(&mut self, leg: usize) -> Result<(), DriveError> {
        let d = self.drive.clone();
        let msgs = [
            Message::SetControllerMode {
                control_mode: ControlMode::Position as u32,
                input_mode: InputMode::Passthrough as u32,
            },
            Message::SetPosGain {
                pos_gain: d.pos_gain as f32,
            },
            Message::SetVelGains {
                vel_gain: d.vel_gain as f32,
                vel_integrator_gain: d.vel_integrator_gain as f32,
            },
            Message::SetLimits {
                velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                current_limit_a: d.current_limit_a as f32,
            },
        ];
        let mut first = Ok(());
        for m in &msgs {
            let r = self.send_to(leg, m);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    /// Change one axis's controller gains (Set_Pos_Gain and Set_Vel_Gains): the walks' own
    /// per-phase gains, and the `[drive]` gains back when they end.
    pub fn set_gains(
        &mut self,
        leg: usize,
        pos_gain: f64,
        vel_gain: f64,
        vel_integrator_gain: f64,
    ) -> Result<(), DriveError> {
        if leg >= LEG_COUNT {
            return Err(DriveError::NoSuchLeg(leg));
        }
        for (what, v) in [
            ("position gain", pos_gain),
            ("velocity gain", vel_gain),
            ("velocity integrator gain", vel_integrator_gain),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(DriveError::NonFinite { leg, what });
            }
        }
        self.send_to(
            leg,
            &Message::SetPosGain {
                pos_gain: pos_gain as f32,
            },
        )?;
        self.send_to(
            leg,
            &Message::SetVelGains {
                vel_gain: vel_gain as f32,
                vel_integrator_gain: vel_integrator_gain as f32,
            },
        )
    }

    /// Make one axis's encoder read `turns` where it is now (Set_Absolute_Position).
    pub fn set_absolute_position(&mut self, leg: usize, turns: f64) -> Result<(), DriveError> {
        if !turns.is_finite() {
            return Err(DriveError::Config(format!(
                "leg {leg}: absolute position {turns} is not finite"
            )));
        }
        self.send_to(
            leg,
            &Message::SetAbsolutePosition {
                position_turns: turns as f32,
            },
        )
    }

    /// The axes that appeared on the bus since the last call, and how (each reported once).
    pub fn take_returned(&mut self) -> [Returned; LEG_COUNT] {
        std::mem::take(&mut self.returned)
    }

    /// CLOSED_LOOP_CONTROL on every axis. Each axis first gets its own measured position as
    /// the target (when known), so arming never makes a leg jump to a stale target.
    pub fn arm(&mut self) -> Result<(), DriveError> {
        let mut first = Ok(());
        for leg in 0..LEG_COUNT {
            if self.feedback[leg].encoder_time_s.is_some() {
                let p = self.feedback[leg].pos_turns;
                let r = self.set_position(leg, p, 0.0);
                if first.is_ok() {
                    first = r;
                }
            }
            let r = self.set_axis_state(leg, AxisState::ClosedLoopControl);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    /// IDLE on every axis (motors unpowered).
    pub fn disarm(&mut self) -> Result<(), DriveError> {
        self.send_all(&Message::SetAxisState {
            requested_state: AxisState::Idle.as_u32(),
        })
    }

    /// Estop every axis (the drives latch ESTOP_REQUESTED until errors are cleared).
    pub fn estop(&mut self) -> Result<(), DriveError> {
        self.send_all(&Message::Estop)
    }

    /// Request an axis state on one leg.
    pub fn set_axis_state(&mut self, leg: usize, state: AxisState) -> Result<(), DriveError> {
        self.send_to(
            leg,
            &Message::SetAxisState {
                requested_state: state.as_u32(),
            },
        )
    }

    /// Clear the errors of one leg's axis.
    pub fn clear_errors(&mut self, leg: usize) -> Result<(), DriveError> {
        self.send_to(leg, &Message::ClearErrors { identify: 0 })
    }

    /// Send a raw frame on the first bus (tests, tools).
    pub fn send_raw(&mut self, frame: &CanFrame) -> Result<(), DriveError> {
        self.send_on(0, frame)
    }

    /// Send a raw frame on the named bus (tests, tools).
    pub fn send_raw_on(&mut self, bus: &str, frame: &CanFrame) -> Result<(), DriveError> {
        let link = self
            .links
            .iter()
            .position(|l| l.name == bus)
            .ok_or_else(|| DriveError::Config(format!("no CAN bus {bus}")))?;
        self.send_on(link, frame)
    }

    /// Position target of one leg's motor, turns, with a velocity feed-forward, turns/s.
    /// Non-finite values are refused, never sent.
    pub fn set_position(
        &mut self,
        leg: usize,
        pos_turns: f64,
        vel_ff_turns_s: f64,
    ) -> Result<(), DriveError> {
        if leg >= LEG_COUNT {
            return Err(DriveError::NoSuchLeg(leg));
        }
        if !pos_turns.is_finite() {
            return Err(DriveError::NonFinite {
                leg,
                what: "position",
            });
        }
        if !vel_ff_turns_s.is_finite() {
            return Err(DriveError::NonFinite {
                leg,
                what: "velocity feed-forward",
            });
        }
        self.send_to(
            leg,
            &Message::SetInputPos {
                input_pos_turns: pos_turns as f32,
                vel_ff_turns_s: vel_ff_turns_s as f32,
                torque_ff_nm: 0.0,
            },
        )
    }

    /// Position targets of all six legs (motor turns) with velocity feed-forwards (turns/s).
    /// Every leg is tried; the first error is returned.
    pub fn send_positions(
        &mut self,
        pos_turns: &[f64; LEG_COUNT],
        vel_ff_turns_s: &[f64; LEG_COUNT],
    ) -> Result<(), DriveError> {
        let mut first = Ok(());
        for leg in 0..LEG_COUNT {
            let r = self.set_position(leg, pos_turns[leg], vel_ff_turns_s[leg]);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    /// Set one axis's current limit (the configured velocity limit kept): the thermal budget,
    /// derating for heat, limp (0 A) and restoring it.
    pub fn set_current_limit(
        &mut self,
        leg: usize,
        current_limit_a: f64,
    ) -> Result<(), DriveError> {
        let msg = Message::SetLimits {
            velocity_limit_turns_s: self.drive.vel_limit_turns_s as f32,
            current_limit_a: current_limit_a as f32,
        };
        self.send_to(leg, &msg)
    }
}
