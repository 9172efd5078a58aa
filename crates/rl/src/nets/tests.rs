use super::*;
use std::collections::HashMap;

fn meta() -> HashMap<String, String> {
    (0..8)
        .map(|i| (format!("key{i}"), format!("value {i}")))
        .collect()
}

/// Same parameters + same metadata ⇒ byte-identical files, whatever the HashMap order; the
/// file reloads into equal parameters and keeps its metadata.
#[test]
fn safetensors_bytes_are_deterministic_and_reload() {
    let arch = GaussianActorArch {
        agents: 2,
        state_dim: 3,
        hidden: 8,
        action_dim: 4,
    };
    let params = arch.init(5).unwrap();
    let a = params.to_safetensors(Some(meta())).unwrap();
    // A map filled in another order (and so, likely, iterated in another order).
    let mut pairs: Vec<(String, String)> = meta().into_iter().collect();
    pairs.reverse();
    let mut reversed = HashMap::with_capacity(64);
    reversed.extend(pairs);
    let b = params.to_safetensors(Some(reversed)).unwrap();
    assert_eq!(a, b);
    for _ in 0..4 {
        assert_eq!(a, params.to_safetensors(Some(meta())).unwrap());
    }
    let len = u64::from_le_bytes(a[..8].try_into().unwrap()) as usize;
    assert_eq!(len % 8, 0, "header padded to 8 bytes");
    assert_eq!(io::safetensors_metadata(&a).unwrap(), meta());

    let other = arch.init(6).unwrap();
    other.load_safetensors(&a).unwrap();
    for (x, y) in params.vars.iter().zip(&other.vars) {
        let d = (x.as_tensor() - y.as_tensor()).unwrap().abs().unwrap();
        assert_eq!(d.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
    }
    // Without metadata: deterministic too, and readable.
    let plain = params.to_safetensors(None).unwrap();
    assert_eq!(plain, params.to_safetensors(Some(HashMap::new())).unwrap());
    assert!(io::safetensors_metadata(&plain).unwrap().is_empty());
    other.load_safetensors(&plain).unwrap();
}

#[test]
fn gaussian_logp_and_entropy_match_the_formulas() {
    let dev = &Device::Cpu;
    let x = Tensor::from_vec(vec![0.3f32, -1.2, 2.0, 0.0], (1, 2, 2), dev).unwrap();
    let mean = Tensor::from_vec(vec![0.1f32, -1.0, 1.5, 0.5], (1, 2, 2), dev).unwrap();
    let log_std = Tensor::from_vec(vec![-0.5f32, 0.2], (1, 1, 2), dev).unwrap();
    let got = gaussian_logp(&x, &mean, &log_std)
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    let ls = [-0.5f64, 0.2];
    let lp = |xs: [f64; 2], ms: [f64; 2]| -> f64 {
        (0..2)
            .map(|d| {
                let z = (xs[d] - ms[d]) / ls[d].exp();
                -0.5 * z * z - ls[d] - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum()
    };
    let want = [lp([0.3, -1.2], [0.1, -1.0]), lp([2.0, 0.0], [1.5, 0.5])];
    for (g, w) in got[0].iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-5, "{g} vs {w}");
    }
    let h = gaussian_entropy(&log_std)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let want_h = ls.iter().sum::<f64>() + (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
    assert!((f64::from(h[0]) - want_h).abs() < 1e-5);
}

#[test]
fn gaussian_actor_init_is_centred_with_the_initial_sigma() {
    let arch = GaussianActorArch {
        agents: 3,
        state_dim: 5,
        hidden: 16,
        action_dim: 4,
    };
    let p = arch.init(1).unwrap().tensors();
    let obs = Tensor::ones((7, 5), DType::F32, &Device::Cpu).unwrap();
    let mean = arch.mean(&p, &obs).unwrap();
    assert_eq!(mean.dims(), &[3, 7, 4]);
    let worst = mean.abs().unwrap().max_all().unwrap();
    assert!(worst.to_scalar::<f32>().unwrap() < 0.05);
    let sd = arch
        .log_std(&p)
        .unwrap()
        .exp()
        .unwrap()
        .flatten_all()
        .unwrap();
    for s in sd.to_vec1::<f32>().unwrap() {
        assert!((s - GAUSSIAN_LOG_STD_INIT.exp()).abs() < 1e-6);
    }
}
