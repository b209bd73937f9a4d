//! Checkpoints: a round trip gives identical outputs; a different configuration is refused with
//! an error naming the mismatch; a damaged file is refused without touching the model.

use sssmnet::{checkpoint, Model, NetConfig};
use tch::{Device, Kind, Tensor};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("sssmnet-ckpt-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("w.safetensors")
}

#[test]
fn round_trip_gives_identical_outputs() {
    let path = tmp("roundtrip");
    let a = Model::new(&NetConfig::fast(), Device::Cpu, 7).unwrap();
    checkpoint::save(&a, &path).unwrap();
    let b = checkpoint::load(&path, Device::Cpu).unwrap();
    assert_eq!(b.config(), a.config());
    tch::manual_seed(0);
    let l = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let r = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let (pa, pb) = (a.predict(&l, &r).unwrap(), b.predict(&l, &r).unwrap());
    assert!(pa.disparity.equal(&pb.disparity), "outputs differ after a round trip");
    // A different seed really gives different weights, so the equality above is not vacuous.
    let c = Model::new(&NetConfig::fast(), Device::Cpu, 8).unwrap();
    assert!(!c.predict(&l, &r).unwrap().disparity.equal(&pa.disparity));
}

#[test]
fn mismatched_configuration_is_refused_with_the_field_named() {
    let path = tmp("mismatch");
    checkpoint::save(&Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap(), &path).unwrap();
    let mut other_cfg = NetConfig::fast();
    other_cfg.feature.channels = 24;
    let mut other = Model::new(&other_cfg, Device::Cpu, 0).unwrap();
    let err = checkpoint::load_into(&mut other, &path).unwrap_err().to_string();
    assert!(err.contains("feature.channels") && err.contains("16") && err.contains("24"), "{err}");
    let mut paper = Model::new(&NetConfig::paper(), Device::Cpu, 0).unwrap();
    let err = checkpoint::load_into(&mut paper, &path).unwrap_err().to_string();
    assert!(err.contains("preset"), "{err}");
}

#[test]
fn damaged_file_is_refused() {
    let path = tmp("damaged");
    checkpoint::save(&Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap(), &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let mut m = Model::new(&NetConfig::fast(), Device::Cpu, 3).unwrap();
    let before: Vec<Tensor> = m.vs.trainable_variables().iter().map(|t| t.copy()).collect();
    assert!(checkpoint::load_into(&mut m, &path).is_err());
    for (a, b) in before.iter().zip(m.vs.trainable_variables()) {
        assert!(a.equal(&b), "a failed load changed the model");
    }
    std::fs::write(&path, b"not a checkpoint").unwrap();
    assert!(checkpoint::load(&path, Device::Cpu).is_err());
}

#[test]
fn warm_start_grows_a_network_that_starts_as_the_old_one() {
    let path = tmp("warmstart");
    let mut small_cfg = NetConfig::fast();
    small_cfg.refinement = Default::default();
    let small = Model::new(&small_cfg, Device::Cpu, 5).unwrap();
    checkpoint::save(&small, &path).unwrap();
    let mut grown = Model::new(&NetConfig::fast(), Device::Cpu, 9).unwrap();
    let fresh = checkpoint::load_matching(&mut grown, &path).unwrap();
    assert!(!fresh.is_empty() && fresh.iter().all(|n| n.starts_with("refinement.")), "{fresh:?}");
    tch::manual_seed(1);
    let l = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let r = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    // The refinement's output layer starts at zero: the grown network predicts what the old one did.
    let (a, b) = (small.predict(&l, &r).unwrap().disparity, grown.predict(&l, &r).unwrap().disparity);
    assert!(a.allclose(&b, 1e-5, 1e-5, false), "max diff {}", (a - b).abs().max().double_value(&[]));
    // Weights of another shape are refused.
    let paper = tmp("warmstart-paper");
    let mut p = NetConfig::paper();
    p.feature.conv_layers = 4;
    checkpoint::save(&Model::new(&p, Device::Cpu, 0).unwrap(), &paper).unwrap();
    let err = checkpoint::load_matching(&mut grown, &paper).unwrap_err().to_string();
    assert!(err.contains("shape") || err.contains("no place"), "{err}");
}
