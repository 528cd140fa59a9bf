//! One plant step of the simulated robot, stage by stage (the module doc of `robot` has the
//! order): injected faults, the frames received, the plant step with the axes, the frames sent.

use super::*;

impl SimRobot {
    pub(super) fn apply_faults(&mut self) {
        let now = self.time_s();
        for f in self.faults.take_pending() {
            match f {
                PendingFault::RaiseError { leg, bits } => {
                    if let Some(a) = self.axes.get_mut(leg) {
                        a.raise_error(bits);
                    }
                }
                PendingFault::Heat { leg, delta_k } => {
                    if let Some(a) = self.axes.get_mut(leg) {
                        a.heat_winding(delta_k);
                    }
                }
                PendingFault::IqSpike {
                    leg,
                    amplitude_a,
                    duration_s,
                } => {
                    if let Some(a) = self.axes.get_mut(leg)
                        && amplitude_a.is_finite()
                        && duration_s.is_finite()
                    {
                        a.iq_disturbance.spike_a = amplitude_a;
                        a.iq_disturbance.spike_until_s = now + duration_s;
                    }
                }
                PendingFault::Push {
                    force_world_n,
                    duration_s,
                } => self.plant.push_body(force_world_n, duration_s),
                PendingFault::Friction { mu } => self.plant.set_friction(mu),
            }
        }
        for (i, a) in self.axes.iter_mut().enumerate() {
            a.iq_disturbance.bias_a = self.faults.iq_bias_a(i);
        }
    }

    pub(super) fn receive(&mut self) {
        for p in 0..self.ports.len() {
            self.receive_on(p);
        }
    }

    fn receive_on(&mut self, port: usize) {
        let now = self.time_s();
        self.rx_buf.clear();
        self.ports[port].drain_into(&mut self.rx_buf);
        for f in &self.rx_buf {
            self.stats.rx_frames += 1;
            let (node, _) = codec::split_id(f.raw_id());
            // A node answers only on its own bus.
            let Some(leg) = self.node_to_leg[node as usize & 63]
                .map(usize::from)
                .filter(|&k| self.port_of_leg[k] == port)
            else {
                self.stats.rx_other_node += 1;
                continue;
            };
            if self.faults.is_offline(leg) {
                self.stats.rx_offline += 1;
                continue;
            }
            if self.faults.drop_frame() {
                self.stats.rx_dropped += 1;
                continue;
            }
            let msg = match codec::decode(f) {
                Ok((_, m)) => m,
                Err(_) => {
                    self.stats.rx_malformed += 1;
                    continue;
                }
            };
            match self.axes[leg].handle(&msg, now) {
                Handled::Ok => self.stats.rx_handled += 1,
                Handled::Ignored => self.stats.rx_ignored += 1,
                Handled::Rejected => self.stats.rx_rejected += 1,
            }
        }
    }

    pub(super) fn plant_step(&mut self) {
        self.apply_faults();
        self.receive();
        let st = match &mut self.plant {
            SimPlant::QuasiStatic(plant) => {
                let h = self.plant_dt_s / self.substeps as f64;
                for _ in 0..self.substeps {
                    for (a, load) in self.axes.iter_mut().zip(self.loads.iter()) {
                        a.substep(load, h);
                    }
                }
                let angles: [f64; LEG_COUNT] =
                    std::array::from_fn(|i| self.axes[i].true_angle_rad());
                plant.step(&angles, self.plant_dt_s)
            }
            SimPlant::Dynamic(plant) => {
                // One physics step per plant step and one cascade evaluation per physics step:
                // the cascade reads the physics' angle, its torque acts for the step, the
                // physics hands the new angle back. `drive_substeps` does not apply: sub-stepping
                // the cascade against a frozen angle changes nothing, each extra physics step
                // costs a whole rapier step (mostly the multibodies' mass matrices), and the
                // cascade's fastest mode (vel_gain·N²/2π over J ≈ 170 /s) is resolved at 1 kHz
                // (h·ω ≈ 0.17).
                let dt = self.plant_dt_s;
                let mut torque: [f64; LEG_COUNT] =
                    std::array::from_fn(|i| self.axes[i].control(dt));
                let (angle, vel) = (plant.hip_angles_rad(), plant.hip_velocities_rad_s());
                for (i, jam) in self.jams.iter().enumerate() {
                    if let Some(at) = jam {
                        // A stiff, well-damped obstacle torque that holds the hip at `at`.
                        torque[i] -= JAM_STIFFNESS_NM_PER_RAD * (angle[i] - at)
                            + JAM_DAMPING_NM_S_PER_RAD * vel[i];
                    }
                }
                plant.step(&torque, dt);
                let angle = plant.hip_angles_rad();
                let vel = plant.hip_velocities_rad_s();
                for (i, a) in self.axes.iter_mut().enumerate() {
                    a.track(angle[i], vel[i], dt);
                }
                plant.state()
            }
        };
        let angles: [f64; LEG_COUNT] = std::array::from_fn(|i| self.axes[i].true_angle_rad());
        if !st.converged {
            self.stats.plant_not_converged += 1;
        }
        for (i, load) in self.loads.iter_mut().enumerate() {
            *load = LoadLinearisation {
                torque_nm: st.hip_load_torque_nm[i],
                slope_nm_per_rad: st.hip_load_stiffness_nm_per_rad[i],
                angle_rad: angles[i],
            };
        }
        self.ticks += 1;
        self.stats.plant_steps += 1;
        let now = self.time_s();
        for a in &mut self.axes {
            a.end_plant_step(now);
        }
        self.emit(now);
    }

    pub(super) fn emit(&mut self, now: f64) {
        // Frames due during the step just finished, [now − dt, now), go out now; half a step of
        // slack keeps float round-off from moving a frame by a whole step.
        let due = now - 0.5 * self.plant_dt_s;
        self.tx_buf.clear();
        for i in 0..LEG_COUNT {
            let offline = self.faults.is_offline(i);
            let silent = offline || self.axes[i].is_rebooting();
            let s = &mut self.schedule[i];
            let fast = s.next_fast_s <= due;
            if fast {
                s.next_fast_s += self.fast_period_s;
                if s.next_fast_s <= due {
                    s.next_fast_s = now + self.fast_period_s;
                }
            }
            let slow = s.next_slow_s <= due;
            if slow {
                s.next_slow_s += self.slow_period_s;
                if s.next_slow_s <= due {
                    s.next_slow_s = now + self.slow_period_s;
                }
            }
            let errors = (self.axes[i].active_errors(), self.axes[i].disarm_reason());
            let error_changed = errors != s.reported_errors;
            s.reported_errors = errors;
            if silent {
                continue;
            }
            let node = self.axes[i].node_id();
            let port = self.port_of_leg[i];
            let a = &mut self.axes[i];
            let tx = &mut self.tx_buf;
            if slow {
                tx.push((port, codec::encode(node, &a.heartbeat())));
            }
            // What the loop uses every cycle at the feedback rate: the encoder and Iq. Get_Torques
            // repeats the Iq sample scaled by Kt and goes at the slow rate (drive::budget).
            if fast {
                let enc = a.encoder_estimates();
                let iq = a.iq(now);
                tx.push((port, codec::encode(node, &enc)));
                tx.push((port, codec::encode(node, &iq)));
            }
            if slow {
                tx.push((port, codec::encode(node, &a.torques())));
                tx.push((port, codec::encode(node, &a.temperature())));
                tx.push((port, codec::encode(node, &a.bus_voltage_current())));
            }
            if error_changed {
                tx.push((port, codec::encode(node, &a.error_message())));
            }
        }
        if self.faults.drop_fraction() > 0.0 {
            let faults = &mut self.faults;
            let before = self.tx_buf.len();
            self.tx_buf.retain(|_| !faults.drop_frame());
            self.stats.tx_dropped += (before - self.tx_buf.len()) as u64;
        }
        if self.faults.duplicate_fraction() > 0.0 {
            let mut out = Vec::with_capacity(2 * self.tx_buf.len());
            for f in self.tx_buf.drain(..) {
                if self.faults.duplicate_frame() {
                    out.push(f);
                    self.stats.tx_duplicated += 1;
                }
                out.push(f);
            }
            self.tx_buf = out;
        }
        if self.faults.reorder_fraction() > 0.0 || !self.held_back.is_empty() {
            // Last step's held-back frames go out after this step's: older after newer.
            let earlier = std::mem::take(&mut self.held_back);
            let mut keep = Vec::with_capacity(self.tx_buf.len() + earlier.len());
            for f in self.tx_buf.drain(..) {
                if self.faults.reorder_frame() {
                    self.held_back.push(f);
                    self.stats.tx_reordered += 1;
                } else {
                    keep.push(f);
                }
            }
            keep.extend(earlier);
            self.tx_buf = keep;
        }
        self.stats.tx_frames += self.tx_buf.len() as u64;
        let delay_s = self.feedback_delay_s + self.faults.extra_delay_s();
        if delay_s > 0.0 || !self.delayed.is_empty() {
            // Latency (`sim.plant_variation.feedback_delay_cycles`, the delay fault): hold the
            // frames, in order (a frame never overtakes an earlier one when the delay shrinks).
            let due = now + delay_s;
            self.delayed
                .extend(self.tx_buf.drain(..).map(|(p, f)| (due, p, f)));
            while self
                .delayed
                .front()
                .is_some_and(|(t, _, _)| *t <= now + 0.5 * self.plant_dt_s)
            {
                if let Some((_, p, f)) = self.delayed.pop_front() {
                    self.tx_buf.push((p, f));
                }
            }
        }
        for (p, port) in self.ports.iter().enumerate() {
            self.send_buf.clear();
            self.send_buf
                .extend(self.tx_buf.iter().filter(|(q, _)| *q == p).map(|(_, f)| *f));
            port.send_all(&self.send_buf);
        }
    }
}
