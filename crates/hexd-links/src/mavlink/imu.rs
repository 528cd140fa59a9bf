//! A MAVLink IMU (`imu.source = "mavlink:…"`): the attitude stream of an IMU or autopilot
//! board on the robot, separate from the ground-station link, and the simulator's stream of the
//! same messages (`serve --sim --imu-stream udp:HOST:PORT`) that tests the path end to end.
//!
//! Accepted: ATTITUDE_QUATERNION (preferred: no gimbal lock), ATTITUDE, and HIGHRES_IMU (roll
//! and pitch from the accelerometer, rates from the gyro). [`sample_of`] is the pure part; the
//! receiver is a thread that reads the UDP socket or serial port and keeps the newest sample
//! with the instant it arrived, which the control loop takes without waiting ([`ImuSource`]).

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ::mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, MavMessage};
use ::mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message};
use hexd_control::control::imu::{ImuSample, ImuSource};
use hexd_core::model::attitude::ImuLink;

/// How long a blocking read waits before the thread looks at its stop flag.
const POLL: Duration = Duration::from_millis(50);

/// The attitude a message carries, if it is one of the accepted three and its numbers are
/// usable.
pub fn sample_of(msg: &MavMessage) -> Option<ImuSample> {
    let s = match msg {
        MavMessage::ATTITUDE_QUATERNION(q) => ImuSample::from_quaternion(
            [q.q1, q.q2, q.q3, q.q4].map(f64::from),
            [q.rollspeed, q.pitchspeed, q.yawspeed].map(f64::from),
        )?,
        MavMessage::ATTITUDE(a) => ImuSample::from_euler(
            [a.roll, a.pitch, a.yaw].map(f64::from),
            [a.rollspeed, a.pitchspeed, a.yawspeed].map(f64::from),
        ),
        MavMessage::HIGHRES_IMU(h) => ImuSample::from_accel(
            [h.xacc, h.yacc, h.zacc].map(f64::from),
            [h.xgyro, h.ygyro, h.zgyro].map(f64::from),
        )?,
        _ => return None,
    };
    s.is_finite().then_some(s)
}

/// ATTITUDE and ATTITUDE_QUATERNION of one sample (what the ground station gets, and what the
/// simulator's stream sends).
pub fn attitude_messages(s: &ImuSample, time_boot_ms: u32) -> [MavMessage; 2] {
    let q = s.quaternion().map(|v| v as f32);
    [
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms,
            roll: s.roll_rad as f32,
            pitch: s.pitch_rad as f32,
            yaw: s.yaw_rad as f32,
            rollspeed: s.roll_rate_rad_s as f32,
            pitchspeed: s.pitch_rate_rad_s as f32,
            yawspeed: s.yaw_rate_rad_s as f32,
        }),
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            rollspeed: s.roll_rate_rad_s as f32,
            pitchspeed: s.pitch_rate_rad_s as f32,
            yawspeed: s.yaw_rate_rad_s as f32,
            ..ATTITUDE_QUATERNION_DATA::DEFAULT
        }),
    ]
}

/// Errors of the IMU link.
#[derive(Debug, thiserror::Error)]
pub enum ImuLinkError {
    #[error("imu.source: cannot listen on UDP {addr}: {source}")]
    Udp {
        addr: String,
        source: std::io::Error,
    },
    #[error("imu.source: cannot open serial port {port}: {reason}")]
    Serial { port: String, reason: String },
    #[error("imu.source: cannot start the IMU thread: {0}")]
    Thread(std::io::Error),
}

type Latest = Arc<Mutex<Option<(Instant, ImuSample)>>>;

/// The receiver: a thread on the link, and the newest sample it heard.
pub struct MavlinkImu {
    latest: Latest,
    /// Arrival instant of the sample last handed to the loop.
    taken: Option<Instant>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Where it listens (the UDP address actually bound).
    pub local: String,
}

fn keep(latest: &Latest, bytes: &[u8]) {
    let mut reader = MavlinkReader::new(bytes);
    while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
        if let Ok(msg) = MavMessage::parse(raw.version(), raw.message_id(), raw.payload())
            && let Some(s) = sample_of(&msg)
            && let Ok(mut l) = latest.lock()
        {
            *l = Some((Instant::now(), s));
        }
    }
}

impl MavlinkImu {
    /// Start listening on `link`.
    pub fn start(link: &ImuLink) -> Result<MavlinkImu, ImuLinkError> {
        let latest: Latest = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, st) = (Arc::clone(&latest), Arc::clone(&stop));
        let (local, body): (String, Box<dyn FnOnce() + Send>) = match link {
            ImuLink::Udp(addr) => {
                let sock = UdpSocket::bind(addr).map_err(|source| ImuLinkError::Udp {
                    addr: addr.clone(),
                    source,
                })?;
                let local = sock
                    .local_addr()
                    .map(|a| a.to_string())
                    .unwrap_or_else(|_| addr.clone());
                sock.set_read_timeout(Some(POLL))
                    .map_err(|source| ImuLinkError::Udp {
                        addr: addr.clone(),
                        source,
                    })?;
                (
                    local,
                    Box::new(move || {
                        let mut buf = [0u8; 2048];
                        while !st.load(Ordering::Relaxed) {
                            if let Ok(n) = sock.recv(&mut buf) {
                                keep(&l, &buf[..n.min(buf.len())]);
                            }
                        }
                    }),
                )
            }
            ImuLink::Serial { port, baud } => {
                let file = serial::open(port, *baud).map_err(|reason| ImuLinkError::Serial {
                    port: port.clone(),
                    reason,
                })?;
                (
                    port.clone(),
                    Box::new(move || {
                        use std::io::Read;
                        let mut file = file;
                        let mut buf = [0u8; 1024];
                        let mut pending: Vec<u8> = Vec::new();
                        while !st.load(Ordering::Relaxed) {
                            match file.read(&mut buf) {
                                Ok(0) => std::thread::sleep(POLL),
                                Ok(n) => {
                                    pending.extend_from_slice(&buf[..n]);
                                    // Parse what is complete; keep at most one frame's tail.
                                    keep(&l, &pending);
                                    let tail = pending.len().saturating_sub(280);
                                    pending.drain(..tail);
                                }
                                Err(_) => std::thread::sleep(POLL),
                            }
                        }
                    }),
                )
            }
        };
        let thread = std::thread::Builder::new()
            .name("hexd-imu".into())
            .spawn(body)
            .map_err(ImuLinkError::Thread)?;
        tracing::info!("IMU: MAVLink attitude stream on {local}");
        Ok(MavlinkImu {
            latest,
            taken: None,
            stop,
            thread: Some(thread),
            local,
        })
    }
}

impl ImuSource for MavlinkImu {
    fn read(&mut self, now_s: f64) -> Option<(f64, ImuSample)> {
        let (at, s) = (*self.latest.lock().ok()?)?;
        if self.taken == Some(at) {
            return None;
        }
        self.taken = Some(at);
        Some((now_s - at.elapsed().as_secs_f64(), s))
    }
}

impl Drop for MavlinkImu {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A serial port in raw mode at a baud rate (termios; no other crate needed).
mod serial {
    use std::fs::{File, OpenOptions};
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::OpenOptionsExt;

    fn speed(baud: u32) -> Option<libc::speed_t> {
        Some(match baud {
            9600 => libc::B9600,
            19200 => libc::B19200,
            38400 => libc::B38400,
            57600 => libc::B57600,
            115200 => libc::B115200,
            230400 => libc::B230400,
            460800 => libc::B460800,
            500000 => libc::B500000,
            921600 => libc::B921600,
            1000000 => libc::B1000000,
            1500000 => libc::B1500000,
            2000000 => libc::B2000000,
            _ => return None,
        })
    }

    pub fn open(port: &str, baud: u32) -> Result<File, String> {
        let sp = speed(baud).ok_or_else(|| {
            format!("baud rate {baud} not supported (9600 … 2000000, the standard rates)")
        })?;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(port)
            .map_err(|e| e.to_string())?;
        let fd = file.as_raw_fd();
        // SAFETY: `fd` is an open descriptor owned by `file` for the whole block; termios is
        // plain data that tcgetattr fills in before anything reads it.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(fd, &mut t) != 0 {
                return Err(format!("{port} is not a serial port (tcgetattr failed)"));
            }
            libc::cfmakeraw(&mut t);
            t.c_cc[libc::VMIN] = 0;
            t.c_cc[libc::VTIME] = 1; // 0.1 s read timeout: the thread sees its stop flag
            if libc::cfsetispeed(&mut t, sp) != 0
                || libc::cfsetospeed(&mut t, sp) != 0
                || libc::tcsetattr(fd, libc::TCSANOW, &t) != 0
            {
                return Err(format!("cannot set {port} to {baud} baud"));
            }
        }
        Ok(file)
    }
}

/// The simulator's IMU stream: ATTITUDE_QUATERNION and ATTITUDE of the plant truth to a UDP
/// address at `imu.stream_rate_hz`, from its own thread, until dropped.
pub struct ImuStream {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ImuStream {
    /// Send `sample()` to `to` (HOST:PORT) every `1 / rate_hz` s.
    pub fn start(
        to: &str,
        rate_hz: f64,
        mut sample: impl FnMut() -> Option<ImuSample> + Send + 'static,
    ) -> Result<ImuStream, ImuLinkError> {
        let err = |source| ImuLinkError::Udp {
            addr: to.to_string(),
            source,
        };
        let sock = UdpSocket::bind("0.0.0.0:0").map_err(err)?;
        sock.connect(to).map_err(err)?;
        let period = Duration::try_from_secs_f64(1.0 / rate_hz.max(1e-3))
            .unwrap_or(Duration::from_millis(20));
        let stop = Arc::new(AtomicBool::new(false));
        let st = Arc::clone(&stop);
        let t0 = Instant::now();
        let thread = std::thread::Builder::new()
            .name("hexd-imu-stream".into())
            .spawn(move || {
                let header = MavHeader {
                    system_id: 1,
                    component_id: 154, // MAV_COMP_ID_IMU
                    sequence: 0,
                };
                let mut seq = 0u8;
                let mut next = Instant::now();
                while !st.load(Ordering::Relaxed) {
                    if let Some(s) = sample() {
                        let ms = u32::try_from(t0.elapsed().as_millis()).unwrap_or(u32::MAX);
                        for m in attitude_messages(&s, ms) {
                            let mut buf = Vec::with_capacity(64);
                            let h = MavHeader {
                                sequence: seq,
                                ..header
                            };
                            seq = seq.wrapping_add(1);
                            if ::mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V2, h, &m)
                                .is_ok()
                            {
                                // A full socket buffer or nobody listening: the next one goes.
                                let _ = sock.send(&buf);
                            }
                        }
                    }
                    next += period;
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    } else {
                        next = now;
                    }
                }
            })
            .map_err(ImuLinkError::Thread)?;
        Ok(ImuStream {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for ImuStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::ardupilotmega::HIGHRES_IMU_DATA;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn each_accepted_message_gives_the_same_attitude() {
        let truth = ImuSample::from_euler([0.2, -0.3, 1.0], [0.1, 0.2, 0.3]);
        for m in attitude_messages(&truth, 5) {
            let s = sample_of(&m).expect("accepted");
            assert!(
                close(s.roll_rad, 0.2) && close(s.pitch_rad, -0.3),
                "{m:?} {s:?}"
            );
            assert!(close(s.yaw_rad, 1.0) && close(s.pitch_rate_rad_s, 0.2));
        }
        let g = 9.81f32;
        let h = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            xacc: g * 0.1f32.sin(),
            yacc: 0.0,
            zacc: -g * 0.1f32.cos(),
            ygyro: 0.5,
            ..HIGHRES_IMU_DATA::DEFAULT
        });
        let s = sample_of(&h).expect("accelerometer");
        assert!(close(s.pitch_rad, 0.1) && close(s.roll_rad, 0.0), "{s:?}");
        assert!(close(s.pitch_rate_rad_s, 0.5));
        // Not an attitude; an attitude that is not a number.
        assert!(sample_of(&MavMessage::HEARTBEAT(Default::default())).is_none());
        let bad = MavMessage::ATTITUDE(ATTITUDE_DATA {
            roll: f32::NAN,
            ..ATTITUDE_DATA::DEFAULT
        });
        assert!(sample_of(&bad).is_none());
        let zero = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA::DEFAULT);
        assert!(
            sample_of(&zero).is_none(),
            "a zero quaternion is no rotation"
        );
    }

    #[test]
    fn stream_to_receiver_over_udp() {
        let mut rx = MavlinkImu::start(&ImuLink::Udp("127.0.0.1:0".into())).unwrap();
        let truth = ImuSample::from_euler([0.05, 0.1, 0.0], [0.0; 3]);
        let _tx = ImuStream::start(&rx.local.clone(), 100.0, move || Some(truth)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        let got = loop {
            if let Some((at, s)) = rx.read(10.0) {
                break Some((at, s));
            }
            if Instant::now() > deadline {
                break None;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let (at, s) = got.expect("a sample within 5 s");
        assert!(at <= 10.0 && at > 9.0, "{at}");
        assert!(close(s.roll_rad, 0.05) && close(s.pitch_rad, 0.1), "{s:?}");
        // Taken once: the same sample is not handed over twice.
        let again = rx.read(10.0);
        assert!(again.is_none_or(|(t, _)| t != at));
    }
}
