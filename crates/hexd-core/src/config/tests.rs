//! The config layer's unit tests.

use super::*;

fn issues_of(text: &str) -> Vec<String> {
    match Config::from_toml_str(text) {
        Ok(_) => vec![],
        Err(e) => e.issues().iter().map(|i| i.to_string()).collect(),
    }
}

#[test]
fn imu_keys_name_themselves() {
    let i = issues_of("[imu]\nsource = \"mavlink:udp:nowhere\"\n");
    assert!(
        i.iter()
            .any(|t| t.contains("imu.source") && t.contains("HOST:PORT")),
        "{i:?}"
    );
    let i = issues_of("[imu]\nstale_s = 0.5\nlost_s = 0.3\n");
    assert!(i.iter().any(|t| t.contains("imu.lost_s")), "{i:?}");
    assert!(i.iter().any(|t| t.contains("imu.stale_s")), "{i:?}");
    assert!(issues_of("[imu]\nsource = \"mavlink:serial:/dev/ttyACM0:921600\"\n").is_empty());
}

#[test]
fn default_is_valid_and_round_trips() {
    let cfg = Config::default();
    cfg.validate().unwrap();
    let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
    assert_eq!(cfg, *again);
    assert_eq!(*ValidConfig::default(), cfg);
}

#[test]
fn legs_name_their_bus_on_the_kind_and_host_of_can_interface() {
    let cfg = Config::default();
    assert_eq!(cfg.default_bus_name(), SIM_DEFAULT_BUS);
    let one = cfg.buses();
    assert_eq!(one.len(), 1);
    assert_eq!(one[0].legs, vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(one[0].interface, CanInterface::Sim);

    let text = "[can]\ninterface = \"socketcand://10.0.0.2:29536/can0\"\n";
    let mut cfg = Config::from_toml_str(text).unwrap().into_inner();
    for leg in &mut cfg.legs[3..] {
        leg.bus = Some("can1".into());
    }
    cfg.validate().unwrap();
    let two = cfg.buses();
    assert_eq!(two.len(), 2);
    assert_eq!(
        (two[0].name.as_str(), &two[0].legs[..]),
        ("can0", &[0, 1, 2][..])
    );
    assert_eq!(
        (two[1].name.as_str(), &two[1].legs[..]),
        ("can1", &[3, 4, 5][..])
    );
    assert_eq!(
        two[1].interface.to_string(),
        "socketcand://10.0.0.2:29536/can1"
    );
    assert_eq!(cfg.leg_bus_name(4), "can1");
    // Written out and read back: the same buses.
    let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
    assert_eq!(*again, cfg);
    let sc = CanInterface::parse("socketcan:vcan0").unwrap();
    assert_eq!(sc.with_channel("vcan1").to_string(), "socketcan:vcan1");
    assert_eq!(sc.channel(), "vcan0");
    for s in ["sim", "socketcan:can0", "socketcand://h:1/can0"] {
        assert_eq!(CanInterface::parse(s).unwrap().to_string(), s);
    }
}

#[test]
fn a_bad_bus_name_is_refused_by_its_key() {
    for bad in ["", "can 1", "socketcan:can1", "a_name_longer_than_15"] {
        let mut cfg = Config::default();
        cfg.legs[2].bus = Some(bad.into());
        let e = cfg.validate().unwrap_err();
        let issues = e.issues();
        assert_eq!(issues.len(), 1, "{bad:?}: {issues:?}");
        assert_eq!(issues[0].path, "legs[2].bus", "{bad:?}");
    }
}

/// The ground station's ids: never hexd's own id (its own looped-back frames would be the
/// ground station) nor 0 (broadcast).
#[test]
fn ground_station_ids_are_not_hexds_own() {
    let got = issues_of("[mavlink]\nsystem_id = 255\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].starts_with("mavlink.gcs_system_id"), "{got:?}");
    let got = issues_of("[mavlink]\nextra_gcs_system_ids = [245, 0, 1]\n");
    assert_eq!(got.len(), 2, "{got:?}");
    assert!(
        got[0].starts_with("mavlink.extra_gcs_system_ids[1]"),
        "{got:?}"
    );
    assert!(
        got[1].starts_with("mavlink.extra_gcs_system_ids[2]"),
        "{got:?}"
    );
    assert!(issues_of("[mavlink]\nsystem_id = 255\ngcs_system_id = 254\n").is_empty());
    assert!(issues_of("[mavlink]\nextra_gcs_system_ids = [245]\n").is_empty());
}

#[test]
fn shipped_file_is_valid_and_equals_defaults() {
    let text = include_str!("../../../../config/xrhex.toml");
    let cfg = Config::from_toml_str(text).unwrap();
    assert_eq!(*cfg, Config::default());
}

#[test]
fn realtime_priority_is_a_sched_fifo_priority() {
    let got = issues_of("[control]\nrealtime_priority = 100\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].starts_with("control.realtime_priority"), "{got:?}");
    assert!(issues_of("[control]\nrealtime_priority = 99\n").is_empty());
}

#[test]
fn sim_plant_is_dynamic_or_quasi_static() {
    assert_eq!(Config::default().sim.plant, PlantKind::Dynamic);
    let cfg = Config::from_toml_str("[sim]\nplant = \"quasi_static\"\n").unwrap();
    assert_eq!(cfg.sim.plant, PlantKind::QuasiStatic);
    let got = issues_of("[sim]\nplant = \"rigid\"\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].contains("sim"), "{got:?}");
}

#[test]
fn sim_leg_model_is_massless_or_multibody() {
    assert_eq!(Config::default().sim.leg_model, LegModel::default());
    for (name, model) in [
        ("massless", LegModel::Massless),
        ("multibody", LegModel::Multibody),
    ] {
        let cfg = Config::from_toml_str(&format!("[sim]\nleg_model = \"{name}\"\n")).unwrap();
        assert_eq!(cfg.sim.leg_model, model);
    }
    let got = issues_of("[sim]\nleg_model = \"rigid\"\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].contains("sim"), "{got:?}");
}

#[test]
fn unknown_key_is_named() {
    let got = issues_of("[robot]\nmass_kgs = 3.0\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].starts_with("robot"), "{got:?}");
    assert!(got[0].contains("mass_kgs"), "{got:?}");
}

#[test]
fn wrong_type_is_named() {
    let got = issues_of("[control]\nrate_hz = \"fast\"\n");
    assert!(got[0].starts_with("control.rate_hz"), "{got:?}");
    assert!(
        got[0].contains("invalid type: string \"fast\""),
        "the reason: {got:?}"
    );
    assert!(got[0].contains("(line 2, column 11)"), "{got:?}");
}

#[test]
fn unknown_key_gives_the_reason_and_the_keys_allowed() {
    let got = issues_of("[control]\nrate_hz = 200.0\nbogus_key = 1\n");
    assert_eq!(got.len(), 1, "{got:?}");
    assert!(got[0].starts_with("control"), "{got:?}");
    assert!(
        got[0].contains("unknown field `bogus_key`, expected one of"),
        "{got:?}"
    );
    assert!(got[0].contains("`rate_hz`"), "{got:?}");
    assert!(got[0].contains("(line 3, column 1)"), "{got:?}");
    let got = issues_of("[control\n");
    assert!(got[0].starts_with("<file>: "), "{got:?}");
    assert!(!got[0].contains("TOML parse error"), "{got:?}");
}

#[test]
fn negative_mass_is_named() {
    let got = issues_of("[robot]\nmass_kg = -9.0\n");
    assert_eq!(
        got,
        vec!["robot.mass_kg: must be in 0.5..=100, found -9".to_string()]
    );
}

#[test]
fn duplicate_node_id_is_named() {
    let mut cfg = Config::default();
    cfg.legs[3].node_id = 1;
    let text = cfg.to_toml();
    let got = issues_of(&text);
    assert!(
        got.contains(&"legs[3].node_id: duplicate of legs[1]".to_string()),
        "{got:?}"
    );
}

#[test]
fn many_problems_all_reported() {
    let mut cfg = Config::default();
    cfg.legs[0].direction = 0;
    cfg.legs[5].node_id = 63;
    cfg.robot.joint_limit_rad = 1.0;
    cfg.control.rate_hz = 0.0;
    cfg.can.interface = "vcan0".into();
    cfg.sim.terrain = "lava".into();
    cfg.mavlink.signing_key = Some("abc".into());
    let paths: Vec<String> = match cfg.validate() {
        Err(ConfigError::Invalid(v)) => v.into_iter().map(|i| i.path).collect(),
        other => panic!("{other:?}"),
    };
    for p in [
        "legs[0].direction",
        "legs[5].node_id",
        "robot.joint_limit_rad",
        "control.rate_hz",
        "can.interface",
        "sim.terrain",
        "mavlink.signing_key",
    ] {
        assert!(paths.iter().any(|x| x == p), "{p} missing from {paths:?}");
    }
}

#[test]
fn wrong_leg_count() {
    let mut cfg = Config::default();
    cfg.legs.pop();
    assert!(matches!(cfg.validate(), Err(ConfigError::Invalid(v)) if v[0].path == "legs"));
}

#[test]
fn interfaces_parse() {
    assert_eq!(CanInterface::parse("sim"), Ok(CanInterface::Sim));
    assert_eq!(
        CanInterface::parse("socketcan:can0"),
        Ok(CanInterface::SocketCan("can0".into()))
    );
    assert_eq!(
        CanInterface::parse("socketcand://127.0.0.1:29536/can0"),
        Ok(CanInterface::Socketcand {
            host: "127.0.0.1".into(),
            port: 29536,
            channel: "can0".into()
        })
    );
    assert!(CanInterface::parse("socketcand://host/can0").is_err());
    assert!(CanInterface::parse("can0").is_err());
}

#[test]
fn terrains_parse() {
    assert_eq!(TerrainSpec::parse("flat"), Ok(TerrainSpec::Flat));
    assert_eq!(
        TerrainSpec::parse("slope:-14:11"),
        Ok(TerrainSpec::Slope {
            pitch_deg: -14.0,
            roll_deg: 11.0
        })
    );
    assert_eq!(
        TerrainSpec::parse("rocks:2"),
        Ok(TerrainSpec::Rocks { seed: 2 })
    );
    assert_eq!(
        TerrainSpec::parse("step:0.092"),
        Ok(TerrainSpec::Step { height_m: 0.092 })
    );
    assert_eq!(
        TerrainSpec::parse("steps:0.092"),
        Ok(TerrainSpec::Steps { height_m: 0.092 })
    );
    assert!(TerrainSpec::parse("steps:0.5").is_err());
    assert!(TerrainSpec::parse("slope:1").is_err());
    assert!(TerrainSpec::parse("rocks:x").is_err());
    assert_eq!(
        TerrainSpec::parse("boulders:3"),
        Ok(TerrainSpec::Boulders { seed: 3 })
    );
    assert!(TerrainSpec::parse("boulders:-1").is_err());
    assert!(TerrainSpec::parse("boulders").is_err());
    assert!(TerrainSpec::parse("boulder:1").is_err_and(|e| e.contains("boulders:SEED")));
    assert!(TerrainSpec::parse("step:1").is_err());
}

/// `config/xrhex.toml` is generated: `hexd config --print-default` writes it byte for byte.
#[test]
fn shipped_file_is_the_generated_one() {
    let text = include_str!("../../../../config/xrhex.toml");
    let generated = default_toml();
    if text != generated {
        let line = text
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .map_or(text.lines().count().min(generated.lines().count()), |i| i);
        panic!(
            "config/xrhex.toml differs from `hexd config --print-default` at line {}: regenerate \
             it with `cargo run --release -- config --print-default > config/xrhex.toml`\n\
             committed: {:?}\ngenerated: {:?}",
            line + 1,
            text.lines().nth(line),
            generated.lines().nth(line)
        );
    }
}

/// Every key the defaults serialize is in the generated file, with its default value: the
/// file's tree is the defaults' tree (a key left out of the declarations would be missing).
#[test]
fn generated_file_holds_every_key() {
    let file: toml::Table = toml::from_str(&default_toml()).unwrap();
    let defaults = toml::Table::try_from(Config::default()).unwrap();
    assert_eq!(file, defaults);
}

/// Every declared key is a field of its section: the file's keys, and only those, parse.
#[test]
fn every_declared_key_is_a_field() {
    let defaults = toml::Table::try_from(Config::default()).unwrap();
    for s in SECTIONS {
        let mut v = defaults.get(s.path.split('.').next().unwrap()).unwrap();
        for p in s.path.split('.').skip(1) {
            v = v.get(p).unwrap();
        }
        let table = if s.array {
            v.as_array().unwrap()[0].as_table().unwrap()
        } else {
            v.as_table().unwrap()
        };
        for k in s.keys {
            assert!(
                table.contains_key(k.name) || k.example.is_some(),
                "{}.{}: declared but not serialized (an optional key needs an example)",
                s.path,
                k.name
            );
            assert!(!k.text().is_empty(), "{}.{} has no doc", s.path, k.name);
        }
        assert_eq!(
            s.keys.len(),
            table.len()
                + s.keys
                    .iter()
                    .filter(|k| !table.contains_key(k.name))
                    .count(),
            "{}: a serialized key is not declared",
            s.path
        );
    }
}

/// docs/configuration.md's key table is the generated one (`hexd config --print-table`).
#[test]
fn the_docs_key_table_is_the_generated_one() {
    let doc = include_str!("../../../../docs/configuration.md");
    let begin = doc
        .find(generate::TABLE_BEGIN)
        .expect("docs/configuration.md has the table's begin marker");
    let end = doc[begin..]
        .find(generate::TABLE_END)
        .map(|i| begin + i + generate::TABLE_END.len() + 1)
        .expect("docs/configuration.md has the table's end marker");
    assert!(
        doc[begin..end.min(doc.len())] == key_table_markdown(),
        "docs/configuration.md's key table is stale: replace it (markers included) with the \
         output of `cargo run --release -- config --print-table`"
    );
}

/// Every live parameter is a numeric key, declared once, at the index it is listed at.
#[test]
fn live_keys_are_numeric_keys_at_their_index() {
    for (i, l) in LIVE_KEYS.iter().enumerate() {
        assert_eq!(l.index, i);
        assert!(
            numeric_key(l.key).is_some(),
            "{}: {} has no range",
            l.name,
            l.key
        );
    }
}

/// The share law may shorten a stance by at most the stride's double support (2·duty − 1), so
/// a lone leg's side always has a leg on the ground; the paper law never shortens, so the bound
/// is not checked for it.
#[test]
fn a_stance_shortening_beyond_the_double_support_is_refused() {
    let mut cfg = Config::default();
    cfg.reactive_walk.law = ReactiveWalkLaw::Share;
    cfg.walk.duty = 0.55;
    cfg.reactive_walk.max_duty_shortening = 0.1;
    cfg.validate().unwrap();
    cfg.reactive_walk.max_duty_shortening = 0.15;
    let e = cfg.validate().unwrap_err();
    let issues = e.issues();
    assert_eq!(issues.len(), 1, "{issues:?}");
    assert_eq!(issues[0].path, "reactive_walk.max_duty_shortening");
    cfg.reactive_walk.law = ReactiveWalkLaw::Paper;
    cfg.validate().unwrap();
}
