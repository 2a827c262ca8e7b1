//! The main job end to end with the `smoke` preset: report files, resume after a kill,
//! and a loop that does not read ground truth.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use odip_agent::selftrain::{Preset, DB_FILE};

fn odip() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odip"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odip-selftrain-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run_smoke(out: &Path, extra: &[&str]) {
    let o = odip().args(["run", "--preset", "smoke", "--quiet", "--out"]).arg(out).args(extra).output().expect("running odip");
    assert!(o.status.success(), "odip run failed:\n{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
}

fn open(out: &Path) -> rusqlite::Connection {
    rusqlite::Connection::open_with_flags(out.join(DB_FILE), rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).unwrap()
}

fn count(c: &rusqlite::Connection, table: &str) -> i64 {
    c.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0)).unwrap()
}

/// Every row of the collected data and of the rounds' pseudo-labels, as text.
fn dump(out: &Path) -> (String, Vec<(String, String)>) {
    let c = open(out);
    let mut h = String::new();
    let mut st = c.prepare("SELECT id, stage, category, idx, seed, hex(udo_png), hex(moa_png), box_x0, box_y0, box_x1, box_y1 FROM gor ORDER BY id").unwrap();
    let mut rows = st.query([]).unwrap();
    while let Some(r) = rows.next().unwrap() {
        let hex: String = r.get(5).unwrap();
        let hex2: String = r.get(6).unwrap();
        h += &format!(
            "{} {} {} {} {} {} {} {} {} {} {}\n",
            r.get::<_, i64>(0).unwrap(),
            r.get::<_, i64>(1).unwrap(),
            r.get::<_, String>(2).unwrap(),
            r.get::<_, i64>(3).unwrap(),
            r.get::<_, i64>(4).unwrap(),
            hex.len(),
            &hex[..64],
            hex2.len(),
            r.get::<_, f64>(7).unwrap(),
            r.get::<_, f64>(9).unwrap(),
            r.get::<_, f64>(10).unwrap()
        );
    }
    let mut st = c.prepare("SELECT gor_id, view, length(png) FROM support ORDER BY gor_id, view").unwrap();
    let rows: Vec<(i64, i64, i64)> = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?))).unwrap().map(|r| r.unwrap()).collect();
    h += &format!("{rows:?}");
    let mut st = c.prepare("SELECT name || ':' || gor_id, json FROM pseudo ORDER BY name, gor_id").unwrap();
    let pseudo = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?))).unwrap().map(|r| r.unwrap()).collect();
    (h, pseudo)
}

fn hash(out: &Path) -> String {
    let json = serde_json::to_string(&Preset::smoke()).unwrap();
    odip_agent::selftrain::Database::open(out.join(DB_FILE), &json).unwrap().content_hash().unwrap()
}

#[test]
fn smoke_run_resumes_after_a_kill_and_never_reads_ground_truth() {
    // 1. an uninterrupted run, and its report
    let a = tmp("a");
    run_smoke(&a, &[]);
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("results.json")).unwrap()).unwrap();
    let rounds = results["odip"].as_array().unwrap();
    assert_eq!(rounds.iter().map(|r| r["label"].as_str().unwrap()).collect::<Vec<_>>(), ["1.1", "1.2", "2"]);
    for r in rounds {
        let ap = r["dense"]["summary"]["ap"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&ap), "AP {ap}");
        assert!(r["train"]["steps"].as_u64().unwrap() >= 1);
        // the cutoff read from the one-shot boxes, never below the preset's floor
        let cutoff = r["pseudo_cutoff"].as_f64().unwrap();
        assert!((0.05..1.0).contains(&cutoff), "pseudo-label cutoff {cutoff}");
    }
    assert!(results["moa_only"].as_array().unwrap().iter().all(|r| r["pseudo_cutoff"].as_f64() == Some(0.0)));
    assert_eq!(rounds[2]["udo_images"].as_u64(), Some(4), "stage 2 pseudo-labels all 4 UDO images so far");
    assert_eq!(results["udo_only"].as_array().unwrap().len(), 2);
    assert_eq!(results["moa_only"].as_array().unwrap().len(), 2);
    assert_eq!(results["baselines"].as_array().unwrap().len(), 2);
    assert_eq!(results["claims"].as_array().unwrap().len(), 4);
    let md = std::fs::read_to_string(a.join("results.md")).unwrap();
    for needle in ["## Stages", "| ODIP stage 2 (8 images)", "## Ablation", "## Pseudo-labels", "## The paper's claims", "Conventional detector, 4 annotated"] {
        assert!(md.contains(needle), "results.md lacks {needle:?}:\n{md}");
    }
    let plot = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(a.join("plot.png")).unwrap())).read_info().unwrap();
    assert!(plot.info().width >= 400);
    for f in ["predictions_odip_2.png", "pseudo_odip_2.png", "predictions_conventional_4.png"] {
        assert!(a.join("sheets").join(f).is_file(), "missing sheet {f}");
    }
    let log = std::fs::read_to_string(a.join("log.jsonl")).unwrap();
    assert!(log.lines().all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()));
    assert_eq!(log.lines().filter(|l| l.contains("\"event\":\"gor\"")).count(), 4);

    // 2. a run killed mid-stage, then resumed with the same command
    let b = tmp("b");
    let mut child = odip().args(["run", "--preset", "smoke", "--quiet", "--out"]).arg(&b).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    let mut second_refused = false;
    let killed_at = loop {
        if let Ok(Some(_)) = child.try_wait() {
            panic!("the smoke run finished before it could be killed");
        }
        let n = if b.join(DB_FILE).exists() {
            rusqlite::Connection::open_with_flags(b.join(DB_FILE), rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
                .ok()
                .and_then(|c| c.query_row("SELECT count(*) FROM gor", [], |r| r.get::<_, i64>(0)).ok())
                .unwrap_or(0)
        } else {
            0
        };
        if n >= 1 && !second_refused {
            // a second run on the same folder while this one is going: refused, naming it
            let o = odip().args(["run", "--preset", "smoke", "--quiet", "--out"]).arg(&b).output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success() && err.contains(&format!("in use by process {}", child.id())), "{err}");
            second_refused = true;
        }
        if n >= 2 && second_refused {
            child.kill().unwrap();
            child.wait().unwrap();
            break n;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "no GOR after 10 minutes");
        std::thread::sleep(Duration::from_millis(20));
    };
    let c = open(&b);
    let (gors, supports) = (count(&c, "gor"), count(&c, "support"));
    assert!(gors >= killed_at && gors < 4, "killed with {gors} GORs");
    assert_eq!(supports, 5 * gors, "every stored GOR has all its supports");
    drop(c);
    // a resume may not switch the evaluation-only truth off halfway
    let o = odip().args(["run", "--preset", "smoke", "--quiet", "--no-truth", "--out"]).arg(&b).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("record_truth"), "{}", String::from_utf8_lossy(&o.stderr));
    run_smoke(&b, &[]);
    let c = open(&b);
    assert_eq!((count(&c, "gor"), count(&c, "support")), (4, 20), "nothing lost, nothing duplicated");
    drop(c);
    assert_eq!(hash(&a), hash(&b), "the resumed run collected exactly what the uninterrupted one did");
    assert_eq!(dump(&a), dump(&b));

    // 3. without the evaluation-only truth table, pseudo-labels and results are identical
    let n = tmp("notruth");
    run_smoke(&n, &["--no-truth"]);
    assert_eq!(count(&open(&n), "truth"), 0);
    assert_eq!(dump(&a), dump(&n), "the loop's pseudo-labels do not depend on ground truth");
    let rn: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(n.join("results.json")).unwrap()).unwrap();
    for (x, y) in results["odip"].as_array().unwrap().iter().zip(rn["odip"].as_array().unwrap()) {
        assert_eq!(x["ycb2d"]["summary"], y["ycb2d"]["summary"]);
        assert_eq!(x["train"]["last_window_loss"], y["train"]["last_window_loss"]);
    }

    // 3b. one training lane instead of two (the jobs one after another, not side by
    // side): the same pseudo-labels, scores and losses
    let one = tmp("onelane");
    run_smoke(&one, &["--threads", "1"]);
    assert_eq!(dump(&a), dump(&one), "the schedule of the jobs does not change what they compute");
    let r1: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(one.join("results.json")).unwrap()).unwrap();
    for key in ["odip", "udo_only", "moa_only", "baselines"] {
        let (x, y) = (results[key].as_array().unwrap(), r1[key].as_array().unwrap());
        assert_eq!(x.len(), y.len(), "{key}");
        for (x, y) in x.iter().zip(y) {
            for set in ["ycb2d", "dense"] {
                assert_eq!(x[set]["summary"], y[set]["summary"], "{key} {set}");
            }
            assert_eq!(x["train"]["last_window_loss"], y["train"]["last_window_loss"], "{key}");
        }
    }

    // 4. a foreign or corrupt database is refused, and left as it was
    let bad = tmp("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join(DB_FILE), b"not a database, just some text long enough for a header of a file").unwrap();
    let o = odip().args(["run", "--preset", "smoke", "--quiet", "--out"]).arg(&bad).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not an odip run database"), "{err}");
    assert_eq!(std::fs::read(bad.join(DB_FILE)).unwrap(), b"not a database, just some text long enough for a header of a file");
    // another grasp policy in the same folder
    let o = odip().args(["run", "--preset", "smoke", "--quiet", "--grasp-policy", "random", "--out"]).arg(&a).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("grasp_policy"), "{}", String::from_utf8_lossy(&o.stderr));
    // another preset in the same folder
    let o = odip().args(["run", "--preset", "quick", "--quiet", "--out"]).arg(&a).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another protocol"));
    for d in [a, b, n, bad] {
        let _ = std::fs::remove_dir_all(d);
    }
}
