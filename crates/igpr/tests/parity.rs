//! Parity with scikit-learn's GaussianProcessRegressor on the fixtures that
//! bench/gp_fixtures.py wrote (tests/fixtures/sklearn_gp.json, committed).
use curb_igpr::{GpParams, Optimizer, Theta, ThetaBounds, log_marginal_likelihood};
use serde_json::Value;

type R = Result<(), Box<dyn std::error::Error>>;

fn fixtures() -> Result<Value, Box<dyn std::error::Error>> {
    let text = include_str!("fixtures/sklearn_gp.json");
    Ok(serde_json::from_str(text)?)
}

fn vec_of(v: &Value, key: &str) -> Result<Vec<f64>, Box<dyn std::error::Error>> {
    v[key]
        .as_array()
        .ok_or_else(|| format!("fixture field `{key}` missing"))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| format!("`{key}`: not a number").into())
        })
        .collect()
}

fn theta_of(v: &Value) -> Result<Theta, Box<dyn std::error::Error>> {
    let g = |k: &str| v[k].as_f64().ok_or_else(|| format!("theta.{k} missing"));
    Ok(Theta::new(g("sigma_f")?, g("length")?, g("sigma_n")?))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn posterior_matches_sklearn_at_fixed_theta() -> R {
    let fx = fixtures()?;
    let cases = fx["fixed"].as_array().ok_or("no fixed cases")?;
    assert!(cases.len() >= 3);
    for c in cases {
        let name = c["name"].as_str().unwrap_or("?");
        let (x, y, xs) = (vec_of(c, "x")?, vec_of(c, "y")?, vec_of(c, "xs")?);
        let theta = theta_of(&c["theta"])?;
        let fit = GpParams::new(theta).check()?.fit(&x, &y)?;
        assert_eq!(fit.jitter(), 0.0, "{name}: no jitter expected");
        let (mean, var) = fit.predict_noisy(&xs);
        let (m_ref, s_ref) = (vec_of(c, "mean")?, vec_of(c, "std")?);
        // Relative error, with an absolute floor of 1e-6 × the output scale for means near 0.
        let scale = m_ref.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for j in 0..xs.len() {
            let em = (mean[j] - m_ref[j]).abs() / m_ref[j].abs().max(scale * 1e-3);
            assert!(
                em <= 1e-6,
                "{name}: mean[{j}] {} vs {} ({em:e})",
                mean[j],
                m_ref[j]
            );
            let es = rel(var[j].sqrt(), s_ref[j]);
            assert!(
                es <= 1e-6,
                "{name}: std[{j}] {} vs {} ({es:e})",
                var[j].sqrt(),
                s_ref[j]
            );
        }
        let lml_ref = c["lml"].as_f64().ok_or("lml")?;
        assert!(
            rel(fit.log_marginal_likelihood(), lml_ref) <= 1e-9,
            "{name}: lml"
        );
        let (lml, grad) = log_marginal_likelihood(&x, &y, &theta, 0.0)?;
        assert!(rel(lml, lml_ref) <= 1e-9);
        let g_ref = vec_of(c, "lml_grad")?;
        for k in 0..3 {
            assert!(
                (grad[k] - g_ref[k]).abs() <= 1e-6 * g_ref[k].abs().max(1.0),
                "{name}: grad[{k}] {} vs {}",
                grad[k],
                g_ref[k]
            );
        }
    }
    Ok(())
}

#[test]
fn gradient_matches_finite_differences() -> R {
    let x: Vec<f64> = (0..15).map(|i| 0.3 * i as f64).collect();
    let y: Vec<f64> = x.iter().map(|v| (1.3 * v).sin()).collect();
    let t = Theta::new(0.8, 0.6, 0.05);
    let (_, g) = log_marginal_likelihood(&x, &y, &t, 0.0)?;
    let l = t.to_log();
    for k in 0..3 {
        let h = 1e-6;
        let (mut a, mut b) = (l, l);
        a[k] += h;
        b[k] -= h;
        let fa = log_marginal_likelihood(&x, &y, &Theta::from_log(a), 0.0)?.0;
        let fb = log_marginal_likelihood(&x, &y, &Theta::from_log(b), 0.0)?.0;
        let fd = (fa - fb) / (2.0 * h);
        assert!(
            (fd - g[k]).abs() < 1e-5 * fd.abs().max(1.0),
            "k={k}: {fd} vs {}",
            g[k]
        );
    }
    Ok(())
}

#[test]
fn optimised_lml_is_at_least_sklearns() -> R {
    let fx = fixtures()?;
    let cases = fx["optimised"].as_array().ok_or("no optimised cases")?;
    for c in cases {
        let name = c["name"].as_str().unwrap_or("?");
        let (x, y) = (vec_of(c, "x")?, vec_of(c, "y")?);
        let b = &c["bounds"];
        let pair = |k: &str| -> Result<(f64, f64), Box<dyn std::error::Error>> {
            let v = vec_of(b, k)?;
            Ok((v[0], v[1]))
        };
        let bounds = ThetaBounds {
            sigma_f: pair("sigma_f")?,
            length: pair("length")?,
            sigma_n: pair("sigma_n")?,
        };
        let lml_ref = c["lml"].as_f64().ok_or("lml")?;
        for opt in [Optimizer::Bfgs, Optimizer::Lbfgs { memory: 5 }] {
            let fit = GpParams::new(theta_of(&c["start"])?)
                .learn(true)
                .bounds(bounds)
                .optimizer(opt)
                .restarts(5)
                .seed(1)
                .check()?
                .fit(&x, &y)?;
            let lml = fit.log_marginal_likelihood();
            assert!(
                lml >= lml_ref - 1e-3,
                "{name} {opt:?}: lml {lml} < sklearn {lml_ref} (theta {:?})",
                fit.theta()
            );
        }
    }
    Ok(())
}
