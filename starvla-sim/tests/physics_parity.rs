//! Physics parity with Python `mujoco` 3.17.0: MetaWorld's Sawyer reach scene driven through its
//! mocap weld and gripper actuators by the controls recorded in the fixture
//! (`fixtures/sim/physics_parity.py`); every body position after 500 steps within 1e-9.

use starvla_sim::{Kind, Physics, assets};

#[test]
fn sawyer_scene_matches_python_mujoco_after_500_steps() {
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/sim/physics_parity.json")).unwrap()).unwrap();
    assert_eq!(fixture["mujoco_version"], "3.17.0");
    let model = assets::file("the metaworld 3.1.1 package", fixture["model"].as_str().unwrap()).unwrap();
    let mut physics = Physics::from_xml(model).unwrap();
    physics.set_weld_data(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0]);
    physics.forward();

    let mocap = fixture["mocap_pos"].as_array().unwrap();
    let ctrl = fixture["ctrl"].as_array().unwrap();
    let steps = fixture["steps"].as_u64().unwrap() as usize;
    assert_eq!(mocap.len(), steps);
    let num = |v: &serde_json::Value| v.as_f64().unwrap();
    for k in 0..steps {
        let m = mocap[k].as_array().unwrap();
        physics.mocap_pos_mut()[0] = [num(&m[0]), num(&m[1]), num(&m[2])];
        physics.mocap_quat_mut()[0] = [1.0, 0.0, 1.0, 0.0];
        let c = ctrl[k].as_array().unwrap();
        physics.ctrl_mut()[0] = num(&c[0]);
        physics.ctrl_mut()[1] = num(&c[1]);
        physics.step(1);
    }

    let names = fixture["body_names"].as_array().unwrap();
    assert_eq!(names.len(), physics.nbody());
    let mut worst = 0.0f64;
    for (i, expected) in fixture["xpos"].as_array().unwrap().iter().enumerate() {
        assert_eq!(physics.body_name(i), names[i].as_str().unwrap());
        let got = physics.body_xpos(i);
        for a in 0..3 {
            worst = worst.max((got[a] - num(&expected[a])).abs());
        }
    }
    for (got, expected) in physics.qpos().iter().zip(fixture["qpos"].as_array().unwrap()) {
        worst = worst.max((got - num(expected)).abs());
    }
    println!("largest |difference| of body positions and qpos: {worst:e}");
    assert!(worst <= 1e-9, "body positions differ from Python mujoco by {worst:e}");
    // The scene did move: the hand followed the mocap body away from its start.
    let hand = physics.body_xpos(physics.id(Kind::Body, "hand").unwrap());
    assert!((hand[1] - 0.6).abs() + (hand[2] - 0.2).abs() > 0.01, "hand did not move: {hand:?}");
}
