//! Body attitude, pure: what an IMU says, in one convention, and how current it is.
//!
//! Every attitude in hexd is the aviation one MAVLink's ATTITUDE uses (body axes forward, right,
//! down): `roll_rad` positive right side down, `pitch_rad` positive nose up, `yaw_rad` the
//! heading, clockwise from above. The sources (the simulator's plant truth, a MAVLink IMU or
//! autopilot board) convert to it once, at their edge; the guard, the upside-down check, the
//! snapshot, the recording and the ground station all read this one.
//!
//! Freshness is judged as for the drives' feedback: a sample younger than `imu.stale_s` is
//! fresh, one younger than `imu.lost_s` stale (the last attitude is still shown, nothing acts on
//! it), anything older (or none yet) lost.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// One attitude reading with its body rates, aviation convention (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ImuSample {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Body rates about the forward, right and down axes, rad/s (0 when the source sends none).
    pub roll_rate_rad_s: f64,
    pub pitch_rate_rad_s: f64,
    pub yaw_rate_rad_s: f64,
}

impl ImuSample {
    /// From Euler angles (roll, pitch, yaw; rad) and body rates (rad/s).
    pub fn from_euler(rpy_rad: [f64; 3], rates_rad_s: [f64; 3]) -> ImuSample {
        ImuSample {
            roll_rad: rpy_rad[0],
            pitch_rad: rpy_rad[1],
            yaw_rad: rpy_rad[2],
            roll_rate_rad_s: rates_rad_s[0],
            pitch_rate_rad_s: rates_rad_s[1],
            yaw_rate_rad_s: rates_rad_s[2],
        }
    }

    /// From a rotation quaternion body → earth (w, x, y, z), as ATTITUDE_QUATERNION carries it.
    /// `None` for a quaternion that is not one (zero length, not a number).
    pub fn from_quaternion(wxyz: [f64; 4], rates_rad_s: [f64; 3]) -> Option<ImuSample> {
        let q = Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
        let n = q.norm();
        if !n.is_finite() || n < 1e-6 {
            return None;
        }
        let (roll, pitch, yaw) = UnitQuaternion::from_quaternion(q).euler_angles();
        Some(ImuSample::from_euler([roll, pitch, yaw], rates_rad_s))
    }

    /// Roll and pitch from an accelerometer at rest (m/s², body forward-right-down; it reads
    /// the reaction to gravity, so −g on the down axis when level), as HIGHRES_IMU carries it.
    /// Yaw is unknown (0). `None` when the reading is not a number or near zero (free fall).
    pub fn from_accel(acc_m_s2: [f64; 3], rates_rad_s: [f64; 3]) -> Option<ImuSample> {
        let [ax, ay, az] = acc_m_s2;
        let n = Vector3::new(ax, ay, az).norm();
        if !n.is_finite() || n < 1.0 {
            return None;
        }
        let roll = (-ay).atan2(-az);
        let pitch = ax.atan2(ay.hypot(az));
        Some(ImuSample::from_euler([roll, pitch, 0.0], rates_rad_s))
    }

    /// The rotation body → earth as a quaternion (w, x, y, z).
    pub fn quaternion(&self) -> [f64; 4] {
        let q = UnitQuaternion::from_euler_angles(self.roll_rad, self.pitch_rad, self.yaw_rad);
        [q.w, q.i, q.j, q.k]
    }

    /// The body's up axis resolved on the vertical: 1 level, 0 on its side, −1 on its back.
    pub fn up_z(&self) -> f64 {
        self.roll_rad.cos() * self.pitch_rad.cos()
    }

    /// The belly faces the sky (the body's up axis points below the horizon).
    pub fn upside_down(&self) -> bool {
        self.up_z() < 0.0
    }

    /// Angle between the body's up axis and the vertical, rad (0 level, π on its back).
    pub fn tilt_rad(&self) -> f64 {
        self.up_z().clamp(-1.0, 1.0).acos()
    }

    /// All fields are numbers.
    pub fn is_finite(&self) -> bool {
        [
            self.roll_rad,
            self.pitch_rad,
            self.yaw_rad,
            self.roll_rate_rad_s,
            self.pitch_rate_rad_s,
            self.yaw_rate_rad_s,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// How current the attitude is (`imu.stale_s`, `imu.lost_s`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ImuFreshness {
    /// Younger than `imu.stale_s`: the guard and the upside-down check use it.
    Fresh,
    /// Older, but younger than `imu.lost_s`: shown, not acted on.
    Stale,
    /// Nothing, or nothing younger than `imu.lost_s` (and always with `imu.source = "none"`).
    #[default]
    Lost,
}

impl ImuFreshness {
    /// The freshness of a sample `age_s` old (`None`: no sample yet).
    pub fn of(age_s: Option<f64>, stale_s: f64, lost_s: f64) -> ImuFreshness {
        match age_s {
            Some(a) if a.is_finite() && a < stale_s => ImuFreshness::Fresh,
            Some(a) if a.is_finite() && a < lost_s => ImuFreshness::Stale,
            _ => ImuFreshness::Lost,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ImuFreshness::Fresh => "fresh",
            ImuFreshness::Stale => "stale",
            ImuFreshness::Lost => "lost",
        }
    }
}

/// Where the attitude comes from (`imu.source`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ImuSourceSpec {
    /// No attitude sensor: the attitude is unknown, the guard is off, upside down comes from
    /// the legs' load.
    None,
    /// The simulator's plant truth with `imu.noise_rad`, `imu.bias_rad` and `imu.latency_s`.
    Sim,
    /// A MAVLink stream (ATTITUDE_QUATERNION, ATTITUDE or HIGHRES_IMU) from an IMU or autopilot
    /// board, separate from the ground-station link.
    Mavlink(ImuLink),
}

/// The link a MAVLink IMU stream arrives on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ImuLink {
    /// Listen for UDP datagrams on this address (`udp:HOST:PORT`).
    Udp(String),
    /// A serial port and its baud rate (`serial:/dev/ttyACM0:921600`).
    Serial { port: String, baud: u32 },
}

impl ImuSourceSpec {
    /// Parse `imu.source`: `none`, `sim`, `mavlink:udp:HOST:PORT` or
    /// `mavlink:serial:PORT:BAUD`. The error says what is wrong.
    pub fn parse(s: &str) -> Result<ImuSourceSpec, String> {
        match s {
            "none" => return Ok(ImuSourceSpec::None),
            "sim" => return Ok(ImuSourceSpec::Sim),
            _ => {}
        }
        let Some(addr) = s.strip_prefix("mavlink:") else {
            return Err(format!(
                "{s:?}: must be \"none\", \"sim\", \"mavlink:udp:HOST:PORT\" or \
                 \"mavlink:serial:PORT:BAUD\""
            ));
        };
        if let Some(hp) = addr.strip_prefix("udp:") {
            let Some((host, port)) = hp.rsplit_once(':') else {
                return Err(format!("{s:?}: udp needs HOST:PORT"));
            };
            if host.is_empty() {
                return Err(format!(
                    "{s:?}: udp needs a host (0.0.0.0 for every interface)"
                ));
            }
            port.parse::<u16>()
                .map_err(|_| format!("{s:?}: bad UDP port {port:?}"))?;
            return Ok(ImuSourceSpec::Mavlink(ImuLink::Udp(hp.to_string())));
        }
        if let Some(pb) = addr.strip_prefix("serial:") {
            let Some((port, baud)) = pb.rsplit_once(':') else {
                return Err(format!("{s:?}: serial needs PORT:BAUD"));
            };
            if port.is_empty() {
                return Err(format!("{s:?}: serial needs a port"));
            }
            let baud = baud
                .parse::<u32>()
                .ok()
                .filter(|b| (1200..=12_000_000).contains(b))
                .ok_or_else(|| format!("{s:?}: bad baud rate {baud:?} (1200..=12000000)"))?;
            return Ok(ImuSourceSpec::Mavlink(ImuLink::Serial {
                port: port.to_string(),
                baud,
            }));
        }
        Err(format!(
            "{s:?}: a MAVLink IMU is \"mavlink:udp:HOST:PORT\" or \"mavlink:serial:PORT:BAUD\""
        ))
    }
}

/// Tracks the latest sample's age and says when the freshness changes (the controller turns
/// each change into an event).
#[derive(Debug, Clone, Default)]
pub struct ImuWatch {
    /// Loop time of the latest sample, s.
    at_s: Option<f64>,
    sample: Option<ImuSample>,
    freshness: ImuFreshness,
    /// A sample ever arrived (before the first, "lost" is "not yet heard").
    heard: bool,
}

impl ImuWatch {
    /// Take a new sample measured at loop time `at_s` (a source's latency makes it older than
    /// now). A sample that is not a number is ignored.
    pub fn sample(&mut self, at_s: f64, s: ImuSample) {
        if !s.is_finite() || !at_s.is_finite() {
            return;
        }
        if self.at_s.is_none_or(|t| at_s >= t) {
            self.at_s = Some(at_s);
            self.sample = Some(s);
            self.heard = true;
        }
    }

    /// Judge at `now_s`; returns the new freshness when it changed.
    pub fn judge(&mut self, now_s: f64, stale_s: f64, lost_s: f64) -> Option<ImuFreshness> {
        let age = self.at_s.map(|t| (now_s - t).max(0.0));
        let f = ImuFreshness::of(age, stale_s, lost_s);
        (f != self.freshness).then(|| {
            self.freshness = f;
            f
        })
    }

    pub fn freshness(&self) -> ImuFreshness {
        self.freshness
    }

    /// Age of the latest sample at `now_s`, s.
    pub fn age_s(&self, now_s: f64) -> Option<f64> {
        self.at_s.map(|t| (now_s - t).max(0.0))
    }

    /// The latest sample unless lost.
    pub fn shown(&self) -> Option<ImuSample> {
        self.sample.filter(|_| self.freshness != ImuFreshness::Lost)
    }

    /// The latest sample only while fresh: what may act on the robot.
    pub fn fresh(&self) -> Option<ImuSample> {
        self.sample
            .filter(|_| self.freshness == ImuFreshness::Fresh)
    }

    pub fn heard(&self) -> bool {
        self.heard
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn quaternion_round_trips_the_euler_angles() {
        for rpy in [
            [0.0, 0.0, 0.0],
            [0.3, -0.2, 1.0],
            [-1.2, 0.7, -2.5],
            [2.8, 0.1, 0.4],
        ] {
            let s = ImuSample::from_euler(rpy, [0.1, 0.2, 0.3]);
            let back = ImuSample::from_quaternion(s.quaternion(), [0.1, 0.2, 0.3]).unwrap();
            assert!(close(back.roll_rad, rpy[0]), "{rpy:?} → {back:?}");
            assert!(close(back.pitch_rad, rpy[1]), "{rpy:?} → {back:?}");
            assert!(close(back.yaw_rad, rpy[2]), "{rpy:?} → {back:?}");
        }
        // Not normalised: still the same rotation.
        let q = ImuSample::from_euler([0.2, 0.1, 0.0], [0.0; 3])
            .quaternion()
            .map(|v| 3.0 * v);
        let s = ImuSample::from_quaternion(q, [0.0; 3]).unwrap();
        assert!(close(s.roll_rad, 0.2) && close(s.pitch_rad, 0.1));
        assert!(ImuSample::from_quaternion([0.0; 4], [0.0; 3]).is_none());
        assert!(ImuSample::from_quaternion([f64::NAN, 0.0, 0.0, 1.0], [0.0; 3]).is_none());
    }

    #[test]
    fn mavlink_quaternion_convention_nose_up_is_positive_pitch() {
        // ATTITUDE_QUATERNION: a rotation of +10° about the body's right (y) axis is nose up.
        let h = 10f64.to_radians() / 2.0;
        let s = ImuSample::from_quaternion([h.cos(), 0.0, h.sin(), 0.0], [0.0; 3]).unwrap();
        assert!(close(s.pitch_rad, 10f64.to_radians()), "{s:?}");
        assert!(close(s.roll_rad, 0.0));
    }

    #[test]
    fn accelerometer_gives_roll_and_pitch() {
        let g = 9.81;
        let level = ImuSample::from_accel([0.0, 0.0, -g], [0.0; 3]).unwrap();
        assert!(close(level.roll_rad, 0.0) && close(level.pitch_rad, 0.0));
        for (r, p) in [(0.3, -0.2), (-0.5, 0.4), (0.0, 1.0)] {
            let f = [
                g * f64::sin(p),
                -g * f64::sin(r) * f64::cos(p),
                -g * f64::cos(r) * f64::cos(p),
            ];
            let s = ImuSample::from_accel(f, [0.0; 3]).unwrap();
            assert!(
                close(s.roll_rad, r) && close(s.pitch_rad, p),
                "{r} {p}: {s:?}"
            );
        }
        let back = ImuSample::from_accel([0.0, 0.0, g], [0.0; 3]).unwrap();
        assert!(back.upside_down());
        assert!(
            ImuSample::from_accel([0.0, 0.0, 0.1], [0.0; 3]).is_none(),
            "free fall"
        );
    }

    #[test]
    fn upside_down_and_tilt() {
        let s = |r: f64, p: f64| ImuSample::from_euler([r, p, 0.0], [0.0; 3]);
        assert!(!s(0.0, 0.0).upside_down());
        assert!(close(s(0.0, 0.0).tilt_rad(), 0.0));
        assert!(!s(FRAC_PI_2 - 0.01, 0.0).upside_down());
        assert!(s(PI, 0.0).upside_down());
        assert!(s(0.0, FRAC_PI_2 + 0.1).upside_down());
        assert!(close(s(0.0, 0.5).tilt_rad(), 0.5));
        assert!(close(s(PI, 0.0).tilt_rad(), PI));
    }

    #[test]
    fn freshness_by_age() {
        use ImuFreshness::*;
        assert_eq!(ImuFreshness::of(None, 0.1, 0.3), Lost);
        assert_eq!(ImuFreshness::of(Some(0.0), 0.1, 0.3), Fresh);
        assert_eq!(ImuFreshness::of(Some(0.1), 0.1, 0.3), Stale);
        assert_eq!(ImuFreshness::of(Some(0.29), 0.1, 0.3), Stale);
        assert_eq!(ImuFreshness::of(Some(0.3), 0.1, 0.3), Lost);
        assert_eq!(ImuFreshness::of(Some(f64::NAN), 0.1, 0.3), Lost);
    }

    #[test]
    fn watch_reports_changes_once_and_hides_a_lost_attitude() {
        let mut w = ImuWatch::default();
        assert_eq!(
            w.judge(0.0, 0.1, 0.3),
            None,
            "lost from the start: no change"
        );
        assert!(!w.heard());
        let s = ImuSample::from_euler([0.1, 0.0, 0.0], [0.0; 3]);
        w.sample(1.0, s);
        assert_eq!(w.judge(1.0, 0.1, 0.3), Some(ImuFreshness::Fresh));
        assert_eq!(w.judge(1.05, 0.1, 0.3), None);
        assert_eq!(w.fresh(), Some(s));
        assert_eq!(w.judge(1.2, 0.1, 0.3), Some(ImuFreshness::Stale));
        assert_eq!(w.fresh(), None);
        assert_eq!(w.shown(), Some(s));
        assert_eq!(w.judge(1.4, 0.1, 0.3), Some(ImuFreshness::Lost));
        assert_eq!(w.shown(), None);
        // An older sample arriving late does not replace a newer one; NaN is ignored.
        w.sample(2.0, s);
        w.sample(1.9, ImuSample::default());
        w.sample(2.1, ImuSample::from_euler([f64::NAN, 0.0, 0.0], [0.0; 3]));
        assert_eq!(w.judge(2.0, 0.1, 0.3), Some(ImuFreshness::Fresh));
        assert_eq!(w.fresh(), Some(s));
        assert!((w.age_s(2.05).unwrap() - 0.05).abs() < 1e-12);
    }

    #[test]
    fn source_spec_parses_and_names_the_problem() {
        assert_eq!(ImuSourceSpec::parse("none"), Ok(ImuSourceSpec::None));
        assert_eq!(ImuSourceSpec::parse("sim"), Ok(ImuSourceSpec::Sim));
        assert_eq!(
            ImuSourceSpec::parse("mavlink:udp:127.0.0.1:14560"),
            Ok(ImuSourceSpec::Mavlink(ImuLink::Udp(
                "127.0.0.1:14560".into()
            )))
        );
        assert_eq!(
            ImuSourceSpec::parse("mavlink:serial:/dev/ttyACM0:921600"),
            Ok(ImuSourceSpec::Mavlink(ImuLink::Serial {
                port: "/dev/ttyACM0".into(),
                baud: 921_600
            }))
        );
        for (bad, why) in [
            ("imu", "must be"),
            ("mavlink:udp:127.0.0.1", "HOST:PORT"),
            ("mavlink:udp::14560", "needs a host"),
            ("mavlink:udp:h:99999", "bad UDP port"),
            ("mavlink:serial:/dev/ttyACM0", "PORT:BAUD"),
            ("mavlink:serial:/dev/ttyACM0:fast", "bad baud"),
            ("mavlink:tcp:h:1", "udp:HOST:PORT"),
        ] {
            let e = ImuSourceSpec::parse(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
