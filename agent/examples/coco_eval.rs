//! COCO bbox evaluation CLI: `coco_eval GT.json DT.json` prints the summary as JSON
//! (pycocotools' `stats` order under `"stats"`, plus the named fields and per-category AP).
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: coco_eval GT.json DT.json");
        std::process::exit(2);
    }
    let run = || -> odip_agent::Result<String> {
        let gt = odip_agent::eval::CocoDataset::load(&args[1])?;
        let dt = odip_agent::eval::load_detections(&args[2])?;
        let s = odip_agent::eval::evaluate_detections(&gt, &dt);
        let mut v = serde_json::to_value(&s).unwrap();
        v["stats"] = serde_json::json!(s.stats());
        Ok(serde_json::to_string(&v).unwrap())
    };
    match run() {
        Ok(s) => println!("{s}"),
        Err(e) => {
            eprintln!("coco_eval: {e}");
            std::process::exit(1);
        }
    }
}
