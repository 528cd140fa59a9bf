//! The recordings' tests: round trips through the MCAP reader, overflow, names, the switch,
//! recovery, write errors.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use hexd_core::config::RecordConfig;

use super::writer::POLL;
use super::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hexd-record-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cycle(t: f64) -> Record {
    let legs = std::array::from_fn(|k| LegObservation {
        index: k,
        angle_rad: 0.1 * k as f64,
        freshness: "fresh",
        temp_source: "model",
        online: true,
        ..Default::default()
    });
    Record::Cycle(Box::new(Cycle {
        observation: Observation { time_s: t, legs },
        targets: Targets {
            time_s: t,
            state: "active",
            behavior: "stand",
            armed: true,
            paused: false,
            walk_speed: 0.0,
            walk_turn: 0.0,
            legs: std::array::from_fn(|k| LegTarget {
                index: k,
                angle_rad: -0.2,
                velocity_rad_s: 0.0,
            }),
        },
        telemetry: Telemetry {
            time_s: t,
            copper_loss_w: 3.5,
            copper_loss_w_avg: 3.4,
            electrical_w: 10.0,
            bus_voltage_v: 24.0,
            bus_current_a: 0.4,
            energy_j: t * 10.0,
            copper_energy_j: t * 3.5,
            cycle_time_us: 20.0,
            legs: std::array::from_fn(|k| LegPower {
                index: k,
                ..Default::default()
            }),
        },
        imu: Some(ImuRecord {
            time_s: t,
            source: "sim".into(),
            freshness: "fresh",
            age_s: Some(0.01),
            roll_rad: Some(0.02),
            pitch_rad: Some(-0.1),
            yaw_rad: Some(0.0),
            roll_rate_rad_s: 0.0,
            pitch_rate_rad_s: 0.5,
            tilt_clock_factor: 1.0,
        }),
    }))
}

/// Everything written comes back through the `mcap` crate's reader: channels, schemas,
/// encodings, counts, times and contents.
#[test]
fn round_trip_through_the_mcap_reader() {
    let d = tmp("rt");
    let path = d.join("rt.mcap");
    let base = 1_700_000_000_000_000_000;
    let s = Session::create(&path, 64, Overflow::Block, true, base, &BTreeMap::new()).unwrap();
    let tap = s.tap();
    for k in 0..10 {
        let t = k as f64 * 0.005;
        assert!(tap.send(cycle(t)));
        assert!(tap.send(Record::CanFrames {
            time_s: t,
            frames: vec![
                RawFrame::new(0x009, &[1, 2, 3, 4, 5, 6, 7, 8], false),
                RawFrame::new(0x00C, &[9], true),
            ],
        }));
    }
    assert!(tap.send(Record::Command(Box::new(CommandRecord {
        time_s: 0.02,
        source: "http",
        command: "arm",
        args: serde_json::json!({"armed": true}),
        accepted: false,
        refusal: Some("denied"),
        reason: Some("legs offline".into()),
    }))));
    assert!(tap.send(Record::Event(Box::new(EventRecord {
        time_s: 1.5,
        id: 7,
        severity: "warning",
        text: "over temperature".into(),
    }))));
    let st = s.finish().unwrap();
    assert_eq!(st.messages, 10 * 4 + 20 + 2, "four per cycle with the IMU");
    assert_eq!(st.dropped, 0);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(st.bytes, bytes.len() as u64);

    let mut per_topic: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        // The schema is valid JSON and names itself.
        let sj: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(sj["title"], schema.name.as_str());
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        per_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, v));
    }
    assert_eq!(per_topic[TOPIC_OBSERVATION].len(), 10);
    assert_eq!(per_topic[TOPIC_TARGETS].len(), 10);
    assert_eq!(per_topic[TOPIC_TELEMETRY].len(), 10);
    assert_eq!(per_topic[TOPIC_CAN].len(), 20);
    assert_eq!(per_topic[TOPIC_IMU].len(), 10);
    assert_eq!(per_topic[TOPIC_IMU][0].1["pitch_rad"], -0.1);
    assert_eq!(per_topic[TOPIC_IMU][0].1["freshness"], "fresh");
    let obs = &per_topic[TOPIC_OBSERVATION];
    for w in obs.windows(2) {
        assert!(w[1].0 > w[0].0, "times increase");
    }
    assert_eq!(obs[0].0, base);
    assert_eq!(obs[3].0, base + 15_000_000);
    assert_eq!(obs[3].1["legs"][2]["angle_rad"], 0.2);
    assert_eq!(obs[3].1["legs"][2]["freshness"], "fresh");
    let can = &per_topic[TOPIC_CAN];
    assert_eq!(
        can[0].1["data"],
        serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8])
    );
    assert_eq!(can[0].1["direction"], "rx");
    assert_eq!(can[1].1["node_id"], 0);
    assert_eq!(can[1].1["cmd_id"], 0x0C);
    assert_eq!(can[1].1["dlc"], 1);
    assert_eq!(can[1].1["direction"], "tx");
    let cmd = &per_topic[TOPIC_COMMAND][0].1;
    assert_eq!(cmd["command"], "arm");
    assert_eq!(cmd["accepted"], false);
    assert_eq!(cmd["reason"], "legs offline");
    let (t, log) = &per_topic[TOPIC_EVENTS][0];
    assert_eq!(*t, base + 1_500_000_000);
    assert_eq!(log["level"], 3);
    assert_eq!(log["message"], "over temperature");
    assert_eq!(log["timestamp"]["sec"], base / 1_000_000_000 + 1);
    assert_eq!(log["timestamp"]["nsec"], 500_000_000);
    // The summary counts what was written.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, st.messages);
    assert_eq!(stats.channel_count, 7);
    let _ = std::fs::remove_dir_all(d);
}

/// A writer that cannot keep up never blocks the sender: the surplus is counted.
#[test]
fn a_full_queue_drops_and_counts() {
    let d = tmp("drop");
    let path = d.join("drop.mcap");
    let s = Session::create(&path, 4, Overflow::Drop, true, 0, &BTreeMap::new()).unwrap();
    let tap = s.tap();
    let t0 = Instant::now();
    let mut sent = 0u64;
    for k in 0..5000 {
        if tap.send(cycle(k as f64 * 0.001)) {
            sent += 1;
        }
    }
    assert!(t0.elapsed() < Duration::from_secs(2), "never waits");
    let st = s.finish().unwrap();
    assert!(st.dropped > 0);
    assert_eq!(st.dropped + sent, 5000);
    assert_eq!(st.messages, 4 * sent);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn names_a_peer_may_choose() {
    for ok in ["run.mcap", "walk-2026_12.16.mcap", "a.mcap"] {
        assert!(check_file_name(ok).is_ok(), "{ok}");
    }
    for bad in [
        "",
        ".mcap",
        ".hidden.mcap",
        "../x.mcap",
        "a/b.mcap",
        "/tmp/x.mcap",
        "x.txt",
        "x.mcap\0",
        "sp ace.mcap",
        "é.mcap",
    ] {
        assert!(
            matches!(check_file_name(bad), Err(RecordError::InvalidName(_))),
            "{bad:?}"
        );
    }
    assert!(check_file_name(&format!("{}.mcap", "a".repeat(124))).is_err());
}

/// Start/stop through the switch; the follower sees each change; refusals name the reason.
#[test]
fn recorder_start_stop_and_refusals() {
    let d = tmp("rec");
    let cfg = RecordConfig {
        dir: d.display().to_string(),
        ..RecordConfig::default()
    };
    let r = Recorder::new(&cfg, 0, Overflow::Drop);
    let mut f = r.follower();
    assert!(f.tap().is_none());
    assert!(matches!(r.stop(), Err(RecordError::NotRecording)));
    assert!(matches!(
        r.start_named(Some("../evil.mcap")),
        Err(RecordError::InvalidName(_))
    ));
    let st = r.start_named(Some("one.mcap")).unwrap();
    assert!(st.recording);
    assert!(matches!(
        r.start_named(Some("two.mcap")),
        Err(RecordError::AlreadyRecording(_))
    ));
    let tap = f.tap().expect("follower sees the start").clone();
    assert!(f.take_new_session());
    assert!(!f.take_new_session());
    assert!(tap.send(cycle(0.0)));
    let done = r.stop().unwrap();
    assert!(!done.recording);
    assert_eq!(done.messages, 4);
    assert!(f.tap().is_none(), "follower sees the stop");
    assert_eq!(r.status(), done);
    // Never overwrites.
    assert!(matches!(
        r.start_named(Some("one.mcap")),
        Err(RecordError::Exists(_))
    ));
    // Without a directory a peer cannot start one.
    let r2 = Recorder::new(&RecordConfig::default(), 0, Overflow::Drop);
    assert!(matches!(
        r2.start_named(None),
        Err(RecordError::NoDirectory)
    ));
    let _ = std::fs::remove_dir_all(d);
}

/// The file as a crash leaves it: the writer closes and syncs a chunk every second, so a
/// copy taken while it runs (plus a torn tail, as a power cut mid-write leaves) is a valid
/// prefix; `recover` turns it into a finished file the readers open, summary included.
#[test]
fn an_unfinished_recording_is_recovered_up_to_its_last_chunk() {
    let d = tmp("recover");
    let path = d.join("live.mcap");
    let meta = BTreeMap::from([("run".to_string(), "crash".to_string())]);
    let s = Session::create(&path, 4096, Overflow::Block, false, 0, &meta).unwrap();
    let tap = s.tap();
    let mut k = 0u64;
    let t0 = Instant::now();
    // More than one flush period of cycles, the writer keeping up.
    while t0.elapsed() < FLUSH_EVERY + Duration::from_millis(300) {
        assert!(tap.send(cycle(k as f64 * 0.002)));
        k += 1;
        std::thread::sleep(Duration::from_micros(500));
    }
    std::thread::sleep(POLL * 3);
    let mut crashed = std::fs::read(&path).unwrap();
    assert!(
        mcap::Summary::read(&crashed).is_err() || mcap::Summary::read(&crashed).unwrap().is_none(),
        "an open recording has no summary yet"
    );
    // A torn last record: a few bytes of a chunk header.
    crashed.extend_from_slice(&[0x06, 0xff, 0xff, 0x00]);
    let torn = d.join("torn.mcap");
    std::fs::write(&torn, &crashed).unwrap();
    drop(s);

    let out = d.join("recovered.mcap");
    let r = recover(&torn, &out).unwrap();
    assert!(!r.input_complete);
    assert!(r.stopped_at.is_some(), "{r:?}");
    assert_eq!(r.metadata, 1);
    assert!(r.messages > 0, "{r:?}");
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.stats.unwrap().message_count, r.messages);
    let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(msgs.len() as u64, r.messages);
    // Everything but the last second or so: the writer flushed at least once after 1 s.
    let last_s = msgs.iter().map(|m| m.log_time).max().unwrap() as f64 * 1e-9;
    let sent_s = (k - 1) as f64 * 0.002;
    assert!(
        last_s > 0.0 && sent_s - last_s < 2.0,
        "{last_s} of {sent_s}"
    );
    // Never overwrites; a finished file comes through whole.
    assert!(matches!(recover(&torn, &out), Err(RecordError::Exists(_))));
    let again = recover(&out, &d.join("again.mcap")).unwrap();
    assert!(again.input_complete);
    assert_eq!(again.messages, r.messages);
    let _ = std::fs::remove_dir_all(d);
}

/// A write error (here an injected ENOSPC) stops the writer: the error is kept in the status,
/// reported once through the tap, the sender never waits, and the file keeps its chunks.
#[test]
fn a_write_error_stops_the_writer_and_is_reported_once() {
    let d = tmp("enospc");
    let cfg = RecordConfig {
        dir: d.display().to_string(),
        ..RecordConfig::default()
    };
    let r = Recorder::new(&cfg, 0, Overflow::Drop);
    let mut f = r.follower();
    r.start_named(Some("full.mcap")).unwrap();
    let tap = f.tap().unwrap().clone();
    assert!(tap.take_failure().is_none());
    assert!(r.inject_write_error(libc::ENOSPC));
    let t0 = Instant::now();
    let mut why = None;
    let mut k = 0;
    while why.is_none() && t0.elapsed() < Duration::from_secs(10) {
        tap.send(cycle(k as f64 * 0.002));
        k += 1;
        why = tap.take_failure();
        std::thread::sleep(Duration::from_millis(1));
    }
    let why = why.expect("the failure is reported");
    assert!(why.contains("No space left on device"), "{why}");
    assert!(tap.take_failure().is_none(), "once");
    let st = r.status();
    assert!(!st.recording);
    assert!(st.error.unwrap().contains("No space left"));
    // The failed session is retired by the next start, which works again.
    r.start_named(Some("next.mcap")).unwrap();
    assert!(r.status().recording);
    r.stop().unwrap();
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn record_dir_must_take_files() {
    let d = tmp("dircheck");
    assert_eq!(check_dir(""), Ok(()));
    assert_eq!(check_dir(&d.display().to_string()), Ok(()));
    assert_eq!(check_dir(&d.join("not/yet").display().to_string()), Ok(()));
    let file = d.join("f");
    std::fs::write(&file, b"x").unwrap();
    assert!(
        check_dir(&file.display().to_string())
            .unwrap_err()
            .contains("not a folder")
    );
    let e = check_dir("/proc").unwrap_err();
    assert!(e.contains("cannot create files in /proc"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn log_times_are_checked() {
    assert_eq!(log_time_ns(5, 1.0), Some(1_000_000_005));
    assert_eq!(log_time_ns(0, -1.0), None);
    assert_eq!(log_time_ns(0, f64::NAN), None);
    assert_eq!(log_time_ns(u64::MAX, 1.0), None);
}
