//! Unit tests of the configuration: the embedded default, merging, unknown keys, errors.

use super::*;

#[test]
fn embedded_default_is_valid() {
    let c = Config::embedded().validate().unwrap();
    assert_eq!(c.time.steps(), 301);
    assert_eq!(c.system().dof(), 2);
    assert_eq!(c.pd_gains(), &c.demo_gains().scaled(c.control.pd_gain_scale));
    // The thesis presets spell a third so that it parses to exactly 1/3.
    assert_eq!("0.3333333333333333".parse::<f64>().unwrap(), 1.0 / 3.0);
}

#[test]
fn partial_file_merges_onto_default() {
    let c = Config::from_toml_str("[system]\nkind = \"pendulum\"\n[rollouts]\nn = 7\n").unwrap();
    assert_eq!(c.system.kind, SystemKind::Pendulum);
    assert_eq!(c.rollouts.n, 7);
    assert_eq!(c.promp.basis, Config::embedded().promp.basis);
    assert_eq!(c.dof(), 1);
}

#[test]
fn unknown_key_is_rejected() {
    let e = Config::from_toml_str("[promp]\nbasis_count = 3\n").unwrap_err();
    assert!(matches!(&e, ConfigError::Parse(m) if m.contains("basis_count")), "{e}");
}

#[test]
fn invalid_values_name_their_key() {
    let mut c = Config::embedded();
    c.rollouts.n = 0;
    assert!(matches!(c.validate(), Err(ConfigError::Invalid { key: "rollouts.n", .. })));
    let mut c = Config::embedded();
    c.demos.via_points = Some(vec![vec![0.0], vec![1.0]]);
    assert!(matches!(c.validate(), Err(ConfigError::Invalid { key: "demos.via_points", .. })));
}

#[test]
fn via_points_parse_from_toml_with_a_default_std() {
    let c =
        Config::from_toml_str("[promp]\nvia = [{ t = 1.0, q = [0.1, 0.2] }, { t = 2.0, q = [0.0, 0.0], std = 0.1 }]\n")
            .unwrap();
    assert_eq!(c.promp.via.len(), 2);
    assert_eq!(c.promp.via[0].std, ViaPoint::DEFAULT_STD);
    assert_eq!(c.promp.via[1].std, 0.1);
    c.validate().unwrap();
    assert!(Config::embedded().promp.via.is_empty());
}

#[test]
fn json_configs_merge_like_toml() {
    let j = Config::from_json_str(r#"{"system": {"kind": "pendulum"}, "rollouts": {"n": 50}, "seed": 3}"#).unwrap();
    let t = Config::from_toml_str("seed = 3\n[system]\nkind = \"pendulum\"\n[rollouts]\nn = 50\n").unwrap();
    assert_eq!(j, t);
    for bad in [r#"[1]"#, r#"{"rollouts": {"count": 5}}"#, r#"{"seed": null}"#, "{"] {
        assert!(Config::from_json_str(bad).is_err(), "{bad}");
    }
}
