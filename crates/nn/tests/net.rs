//! The two backends of [`Net`] compute the same function and the same derivatives:
//! Burn (here on its `flex` CPU backend) against the hand-written dense passes, on the
//! network shapes the agents use, with every activation.

use probrl_estimators::Rng;
use probrl_nn::{DenseActivation, DenseMlp, Net, NetBackend, NetCache};

fn close(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = a.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        // f32 sums in another order: a few ulps of the largest magnitude.
        assert!(
            (x - y).abs() <= 2e-5 * scale,
            "{what}[{i}]: dense {x} vs burn {y} (scale {scale})"
        );
    }
}

fn normals(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n).map(|_| rng.normal() as f32).collect()
}

#[test]
fn burn_backend_matches_dense_forward_and_gradients() {
    let burn = NetBackend::from_name("burn-cpu").unwrap();
    for (sizes, activation, batch) in [
        (vec![17, 256, 256, 1], DenseActivation::Relu, 256),
        (vec![11, 64, 64, 3], DenseActivation::Tanh, 33),
        (vec![5, 8, 2], DenseActivation::LeakyRelu(0.2), 1),
    ] {
        let mut rng = Rng::new(7);
        let init = DenseMlp::new(&sizes, activation, &mut rng);
        let dense = Net::on(init.clone(), &NetBackend::Dense);
        let on_burn = Net::on(init, &burn);
        assert_eq!(dense.params(), on_burn.params());
        let x = normals(batch * sizes[0], &mut rng);
        let d_out = normals(batch * sizes[sizes.len() - 1], &mut rng);
        let (mut cd, mut cb) = (NetCache::default(), NetCache::default());
        dense.forward(&x, batch, &mut cd);
        on_burn.forward(&x, batch, &mut cb);
        close("output", cd.output(), cb.output());

        let mut gd = vec![0.0; dense.params().len()];
        let mut gb = vec![0.0; dense.params().len()];
        dense.backward(&mut cd, &d_out, &mut gd);
        on_burn.backward(&mut cb, &d_out, &mut gb);
        close("parameter gradient", &gd, &gb);
        // After a backward (which consumed Burn's graph), both input gradients.
        let xd = dense.input_gradient(&mut cd, &d_out);
        let xb = on_burn.input_gradient(&mut cb, &d_out);
        close("input gradient", &xd, &xb);
        // Another output-gradient on the same pass: Burn re-records it.
        let d2: Vec<f32> = d_out.iter().map(|v| -2.0 * v).collect();
        close(
            "second input gradient",
            &dense.input_gradient(&mut cd, &d2),
            &on_burn.input_gradient(&mut cb, &d2),
        );
        // Backward accumulates, as the dense pass does.
        on_burn.backward(&mut cb, &d_out, &mut gb);
        let twice: Vec<f32> = gd.iter().map(|g| 2.0 * g).collect();
        close("accumulated gradient", &twice, &gb);

        let mut one = vec![0.0; sizes[sizes.len() - 1]];
        let mut one_burn = one.clone();
        let mut scratch = [Vec::new(), Vec::new()];
        dense.forward_one(&x[..sizes[0]], &mut one, &mut scratch);
        on_burn.forward_one(&x[..sizes[0]], &mut one_burn, &mut scratch);
        close("forward_one", &one, &one_burn);
    }
}

#[test]
fn parameter_edits_reach_the_burn_device() {
    let burn = NetBackend::from_name("burn-cpu").unwrap();
    let mut rng = Rng::new(3);
    let init = DenseMlp::new(&[3, 4, 1], DenseActivation::Relu, &mut rng);
    let mut dense = Net::on(init.clone(), &NetBackend::Dense);
    let mut on_burn = Net::on(init, &burn);
    for net in [&mut dense, &mut on_burn] {
        for p in net.params_mut() {
            *p *= 0.5;
        }
    }
    let x = [0.3, -1.2, 2.0];
    let (mut cd, mut cb) = (NetCache::default(), NetCache::default());
    dense.forward(&x, 1, &mut cd);
    on_burn.forward(&x, 1, &mut cb);
    close("halved output", cd.output(), cb.output());
    assert!(on_burn.set_params(&[0.0; 3]).is_err());
}

#[test]
fn unknown_device_names_are_clear_errors() {
    let e = NetBackend::from_name("tpu").unwrap_err().to_string();
    assert!(e.contains("tpu") && e.contains("burn-cpu"), "{e}");
    if !cfg!(feature = "cuda") {
        let e = NetBackend::from_name("cuda").unwrap_err().to_string();
        assert!(e.contains("--features cuda"), "{e}");
    }
}
