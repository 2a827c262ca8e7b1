//! Writes a freshly initialised checkpoint: `save_checkpoint fsod|conventional PATH [seed]`
//! → `PATH.safetensors` + `PATH.json`, and prints `{name: [shape, sum]}` as JSON so that
//! readers in other languages can be checked against it.
use odip_agent::detect::{ConventionalModel, DetectorConfig, FewShotModel};

fn main() -> odip_agent::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let seed = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let cfg = DetectorConfig::tiny();
    let map = if a[1] == "fsod" {
        let m = FewShotModel::new(&cfg, seed)?;
        m.save(&a[2])?;
        m.varmap
    } else {
        let m = ConventionalModel::new(&cfg, &[1, 2, 3, 4], seed)?;
        m.save(&a[2])?;
        m.varmap
    };
    let data = map.data().lock().unwrap();
    let mut out = serde_json::Map::new();
    for (name, v) in data.iter() {
        let sum: f64 = v.as_tensor().to_dtype(candle_core::DType::F64)?.sum_all()?.to_scalar()?;
        out.insert(name.clone(), serde_json::json!([v.dims(), sum]));
    }
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}
