//! Generated datasets follow the COCO detection schema, and are
//! deterministic from the seed whatever the thread count.

use odip_env::dataset::{generate, DatasetKind};
use serde_json::Value;

#[test]
fn datasets_follow_the_coco_schema() {
    for kind in [DatasetKind::Ycb2d, DatasetKind::DenseYcb2d, DatasetKind::Finetune, DatasetKind::Base, DatasetKind::Pretrain] {
        let dir = std::env::temp_dir().join(format!("odip-coco-{}-{}", kind.name(), std::process::id()));
        generate(kind, 3, 9, 96, 1, &dir, &|_| {}).unwrap();
        let v: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("annotations.json")).unwrap()).unwrap();
        for key in ["info", "images", "annotations", "categories"] {
            assert!(v.get(key).is_some(), "{}: missing {key}", kind.name());
        }
        let cats: Vec<u64> = v["categories"].as_array().unwrap().iter().map(|c| c["id"].as_u64().unwrap()).collect();
        let want = if kind == DatasetKind::Pretrain { 20 } else { 12 };
        assert_eq!(cats, (1..=want).collect::<Vec<u64>>(), "{}", kind.name());
        let mut image_ids = std::collections::HashSet::new();
        for im in v["images"].as_array().unwrap() {
            let id = im["id"].as_u64().unwrap();
            assert!(image_ids.insert(id));
            let path = dir.join(im["file_name"].as_str().unwrap());
            let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
            let info = dec.read_info().unwrap().info().clone();
            assert_eq!((info.width, info.height), (im["width"].as_u64().unwrap() as u32, im["height"].as_u64().unwrap() as u32));
        }
        let anns = v["annotations"].as_array().unwrap();
        assert!(!anns.is_empty(), "{}: no annotations", kind.name());
        let mut ann_ids = std::collections::HashSet::new();
        for a in anns {
            assert!(ann_ids.insert(a["id"].as_u64().unwrap()));
            assert!(image_ids.contains(&a["image_id"].as_u64().unwrap()));
            let c = a["category_id"].as_u64().unwrap();
            match kind {
                DatasetKind::Base => assert!((5..=12).contains(&c), "base scenes hold base categories only"),
                DatasetKind::Pretrain => assert!(c >= 5, "pretraining scenes hold no novel category"),
                _ => assert!(c <= 4, "novel scenes hold novel categories only"),
            }
            let b: Vec<f64> = a["bbox"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert!(b.len() == 4 && b[2] > 0.0 && b[3] > 0.0 && b[0] >= 0.0 && b[1] >= 0.0 && b[0] + b[2] <= 96.0 && b[1] + b[3] <= 96.0, "bbox {b:?}");
            assert!(a["area"].as_f64().unwrap() > 0.0);
            assert!(matches!(a["iscrowd"].as_u64(), Some(0 | 1)));
        }
        if kind == DatasetKind::Pretrain {
            let extra = anns.iter().filter(|a| a["category_id"].as_u64().unwrap() >= 13).count();
            assert!(extra > 0 && extra < anns.len(), "pretrain: {extra} of {} objects are extra shapes", anns.len());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn dataset_files_do_not_depend_on_thread_count() {
    let a = std::env::temp_dir().join(format!("odip-det-a-{}", std::process::id()));
    let b = std::env::temp_dir().join(format!("odip-det-b-{}", std::process::id()));
    let da = generate(DatasetKind::Ycb2d, 4, 3, 64, 1, &a, &|_| {}).unwrap();
    let db = generate(DatasetKind::Ycb2d, 4, 3, 64, 2, &b, &|_| {}).unwrap();
    assert_eq!(da, db);
    for i in 0..4 {
        let f = format!("images/{i:06}.png");
        assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

/// A universe dataset lists exactly its generated categories, each with its shape family
/// as supercategory; its objects are of those categories only; the same seed gives the
/// same files on one or two threads; and an out-of-range universe is refused by name.
#[test]
fn universe_datasets_list_their_generated_categories() {
    let kind = DatasetKind::universe(40, 30).unwrap();
    let dirs: Vec<_> = [1usize, 2].iter().map(|t| std::env::temp_dir().join(format!("odip-coco-universe-{t}-{}", std::process::id()))).collect();
    for (t, dir) in [1usize, 2].iter().zip(&dirs) {
        generate(kind, 4, 5, 96, *t, dir, &|_| {}).unwrap();
    }
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(read(&dirs[0], "annotations.json"), read(&dirs[1], "annotations.json"));
    for i in 0..4 {
        let f = format!("images/{i:06}.png");
        assert_eq!(read(&dirs[0], &f), read(&dirs[1], &f), "{f}");
    }
    let v: Value = serde_json::from_slice(&read(&dirs[0], "annotations.json")).unwrap();
    let cats = v["categories"].as_array().unwrap();
    assert_eq!(cats.iter().map(|c| c["id"].as_u64().unwrap()).collect::<Vec<_>>(), (1040..1070).collect::<Vec<u64>>());
    assert_eq!(cats[0]["name"], "u0040");
    assert!(cats.iter().all(|c| c["supercategory"].as_str().unwrap().starts_with("universe/")));
    let anns = v["annotations"].as_array().unwrap();
    assert!(anns.len() >= 16, "{} objects in 4 scenes", anns.len());
    assert!(anns.iter().all(|a| (1040..1070).contains(&a["category_id"].as_u64().unwrap())));
    for d in &dirs {
        let _ = std::fs::remove_dir_all(d);
    }
    for (first, count) in [(0, 1), (4090, 10), (0, 5000)] {
        let e = DatasetKind::universe(first, count).unwrap_err().to_string();
        assert!(e.contains(&first.to_string()) || e.contains(&count.to_string()), "{e}");
    }
}
