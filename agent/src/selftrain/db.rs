//! The run's database: SQLite (bundled), WAL mode, one transaction per GOR.
//!
//! Algorithm 1's three databases (`D_UDO`, `D_MOA`, `D_Support`) are the tables `gor`
//! (the UDO and MOA images as PNG, the one-shot box, the pick box when the robot found
//! one) and `support` (the close-ups as
//! PNG). Besides them: `meta` (the preset, so a resumed run checks it is the same
//! protocol), `model` (the safetensors of `f_0` and of each round's model, so a resumed
//! run can pseudo-label with the previous model), `result` (each finished round and
//! baseline, as JSON), `pseudo` (the pseudo-labels each round inferred) and `truth`
//! (the simulator's ground truth of each UDO image and the one-shot and pick boxes' IoUs:
//! **evaluation only**, read by [`Database::udo_truth`] for pseudo-label precision and
//! recall, never by the training loop).
//!
//! Every write is one transaction: a process killed at any moment leaves the database
//! at the last finished GOR, round or baseline, and the same command resumes from there.
//! An open [`Database`] holds the folder's [`RunLock`]: a second run on the same
//! folder, in this process or another, is refused before it touches the file.
use odip_env::image::{PixelBox, RgbImage};
use odip_env::Category;
use rusqlite::{params, Connection, OptionalExtension};
use serde::{de::DeserializeOwned, Serialize};
use std::path::{Path, PathBuf};

use super::RunLock;
use crate::detect::data::decode_png;
use crate::error::{AgentError, Result};

/// `PRAGMA application_id` of an odip run database: "ODIP" in ASCII.
pub const APPLICATION_ID: i32 = 0x4F44_4950;
/// `PRAGMA user_version`: the schema version (2: the pick box and its IoU).
pub const SCHEMA_VERSION: i32 = 2;

const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE gor (
    id INTEGER PRIMARY KEY,
    stage INTEGER NOT NULL, category TEXT NOT NULL, idx INTEGER NOT NULL,
    seed INTEGER NOT NULL, attempts INTEGER NOT NULL, resets INTEGER NOT NULL,
    udo_png BLOB NOT NULL, moa_png BLOB NOT NULL,
    box_x0 REAL NOT NULL, box_y0 REAL NOT NULL, box_x1 REAL NOT NULL, box_y1 REAL NOT NULL,
    pick_x0 REAL, pick_y0 REAL, pick_x1 REAL, pick_y1 REAL,
    UNIQUE (stage, category, idx)
);
CREATE TABLE support (gor_id INTEGER NOT NULL REFERENCES gor(id), view INTEGER NOT NULL, png BLOB NOT NULL,
    PRIMARY KEY (gor_id, view));
CREATE TABLE truth (gor_id INTEGER PRIMARY KEY REFERENCES gor(id), udo_json TEXT NOT NULL, one_shot_iou REAL, pick_iou REAL);
CREATE TABLE model (name TEXT PRIMARY KEY, weights BLOB NOT NULL);
CREATE TABLE result (name TEXT PRIMARY KEY, json TEXT NOT NULL);
CREATE TABLE pseudo (name TEXT NOT NULL, gor_id INTEGER NOT NULL, json TEXT NOT NULL, PRIMARY KEY (name, gor_id));
";

/// One GOR as the databases hold it.
#[derive(Clone, Debug)]
pub struct GorEntry {
    pub id: i64,
    pub stage: usize,
    pub category: Category,
    /// Index among the GORs of this stage and category.
    pub idx: usize,
    /// Seed of the pile reset that gave it, and how many grasps and resets it took.
    pub seed: u64,
    pub attempts: usize,
    pub resets: usize,
    pub udo: RgbImage,
    pub moa: RgbImage,
    /// The one-shot box in the MOA image (pixels).
    pub one_shot: PixelBox,
    /// The pick box in the UDO image (pixels), when the robot found one.
    pub pick: Option<PixelBox>,
    pub supports: Vec<RgbImage>,
}

/// A collected GOR as the run stores it (what the cell returned, with its
/// bookkeeping), from the run's own cell or from an executor's; stored under its key
/// `(stage, category, idx)` by [`Database::insert_gor`].
pub struct GorRow {
    pub udo: RgbImage,
    pub moa: RgbImage,
    pub supports: Vec<RgbImage>,
    pub one_shot: PixelBox,
    pub pick: Option<PixelBox>,
    /// Seed of the pile reset that gave it, and how many grasps and resets it took.
    pub seed: u64,
    pub attempts: usize,
    pub resets: usize,
    /// Evaluation only: the UDO image's ground truth (JSON) and the one-shot and pick
    /// boxes' IoUs.
    pub truth_json: Option<String>,
    pub one_shot_iou: Option<f32>,
    pub pick_iou: Option<f32>,
}

/// The run database (see the module docs).
pub struct Database {
    conn: Connection,
    path: PathBuf,
    _lock: RunLock,
}

fn sql(path: &Path) -> impl Fn(rusqlite::Error) -> AgentError + '_ {
    move |e| AgentError::Io(format!("{}: {e}", path.display()))
}

impl Database {
    /// Opens (or creates) the database at `path` for the protocol `preset_json`.
    ///
    /// Errors, leaving the file as it was: a file that is not SQLite (corrupt), an
    /// SQLite file of another application or schema version, or a run of another
    /// protocol (`preset_json` differs from the stored one); and
    /// [`AgentError::Busy`] when another open `Database` holds the file.
    pub fn open(path: impl AsRef<Path>, preset_json: &str) -> Result<Database> {
        let path = path.as_ref().to_path_buf();
        let lock = RunLock::acquire(&path)?;
        let existed = path.exists() && std::fs::metadata(&path).map(|m| m.len() > 0).unwrap_or(false);
        let conn = Connection::open(&path).map_err(sql(&path))?;
        let p2 = path.clone();
        let e = sql(&p2);
        let app: i32 = conn
            .query_row("PRAGMA application_id", [], |r| r.get(0))
            .map_err(|err| AgentError::Data(format!("{} is not an odip run database (not SQLite, or corrupt): {err}", path.display())))?;
        let tables: i64 = conn.query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0)).map_err(&e)?;
        // an empty SQLite file with no tables: a first open killed before its schema
        // transaction committed (the WAL pragma writes a header first); start it afresh
        let existed = existed && !(app == 0 && tables == 0);
        if existed && app != APPLICATION_ID {
            return Err(AgentError::Data(format!(
                "{} is not an odip run database (application_id {app:#x}, {tables} tables); refusing to touch it",
                path.display()
            )));
        }
        if existed {
            let version: i32 = conn.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(&e)?;
            if version != SCHEMA_VERSION {
                return Err(AgentError::Data(format!("{}: schema version {version}, this odip reads {SCHEMA_VERSION}", path.display())));
            }
            let stored: Option<String> = conn.query_row("SELECT value FROM meta WHERE key = 'preset'", [], |r| r.get(0)).optional().map_err(&e)?;
            match stored {
                Some(s) if s == preset_json => {}
                Some(s) => {
                    let old = serde_json::from_str::<serde_json::Value>(&s).unwrap_or_default();
                    let new = serde_json::from_str::<serde_json::Value>(preset_json).unwrap_or_default();
                    let differ: Vec<&str> = match (old.as_object(), new.as_object()) {
                        (Some(o), Some(n)) => {
                            n.keys().chain(o.keys().filter(|k| !n.contains_key(*k))).filter(|k| o.get(*k) != n.get(*k)).map(String::as_str).collect()
                        }
                        _ => Vec::new(),
                    };
                    return Err(AgentError::Data(format!(
                        "{} holds a run of another protocol (preset {:?} with other settings: {}; made by another odip or preset); use another --out to start a new run",
                        path.display(),
                        old["name"].as_str().unwrap_or_default(),
                        match (old.is_object() && new.is_object(), differ.is_empty()) {
                            (false, _) => "unreadable".to_string(),
                            (true, true) => "none at the top level, the text differs".to_string(),
                            (true, false) => differ.join(", "),
                        }
                    )));
                }
                None => return Err(AgentError::Data(format!("{}: the run database has no preset row (corrupt)", path.display()))),
            }
        }
        conn.pragma_update(None, "journal_mode", "WAL").map_err(&e)?;
        conn.pragma_update(None, "synchronous", "NORMAL").map_err(&e)?;
        conn.pragma_update(None, "foreign_keys", "ON").map_err(&e)?;
        conn.busy_timeout(std::time::Duration::from_secs(10)).map_err(&e)?;
        let mut db = Database { conn, path, _lock: lock };
        if !existed {
            let tx = db.conn.transaction().map_err(sql(&db.path))?;
            tx.execute_batch(SCHEMA).map_err(sql(&db.path))?;
            tx.pragma_update(None, "application_id", APPLICATION_ID).map_err(sql(&db.path))?;
            tx.pragma_update(None, "user_version", SCHEMA_VERSION).map_err(sql(&db.path))?;
            tx.execute("INSERT INTO meta (key, value) VALUES ('preset', ?1)", [preset_json]).map_err(sql(&db.path))?;
            tx.commit().map_err(sql(&db.path))?;
        }
        Ok(db)
    }

    /// The preset JSON a run database at `path` was made with, read without opening it
    /// for writing (for tools that re-examine a finished run).
    pub fn stored_preset(path: impl AsRef<Path>) -> Result<String> {
        let path = path.as_ref();
        let conn = Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(sql(path))?;
        conn.query_row("SELECT value FROM meta WHERE key = 'preset'", [], |r| r.get(0))
            .map_err(|e| AgentError::Data(format!("{}: no preset stored ({e}); not an odip run database", path.display())))
    }

    /// A value of the `meta` table.
    pub fn meta(&self, key: &str) -> Result<Option<String>> {
        self.conn.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0)).optional().map_err(self.err())
    }

    /// Stores `key = value` in `meta` on first use; later, refuses another value (a run
    /// must not mix, e.g., GORs of two grasp policies). The error names both values.
    pub fn pin_meta(&mut self, key: &str, value: &str) -> Result<()> {
        match self.meta(key)? {
            None => {
                self.conn.execute("INSERT INTO meta (key, value) VALUES (?1, ?2)", params![key, value]).map_err(self.err())?;
                Ok(())
            }
            Some(v) if v == value => Ok(()),
            Some(v) => Err(AgentError::Data(format!(
                "{}: this run was made with {key} {v:?}, not {value:?}; use the same one to resume, or another --out",
                self.path.display()
            ))),
        }
    }

    /// [`Self::pin_meta`] for a setting that decides how GORs are collected and that
    /// older runs did not record: a database that already holds GORs but not `key`
    /// was collected under the setting's earlier value, so it is refused too.
    pub fn pin_gor_meta(&mut self, key: &str, value: &str) -> Result<()> {
        if self.meta(key)?.is_none() && self.row_counts()?[0] > 0 {
            return Err(AgentError::Data(format!(
                "{}: this run's GORs were collected before {key} was recorded (by an older odip, under another rule); \
                 resuming would mix the two: use another --out",
                self.path.display()
            )));
        }
        self.pin_meta(key, value)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self) -> impl Fn(rusqlite::Error) -> AgentError + '_ {
        sql(&self.path)
    }

    /// Stores one GOR (images, box, supports, evaluation truth) in one transaction;
    /// returns its id. A GOR already stored for `(stage, category, idx)` is an error.
    pub fn insert_gor(&mut self, stage: usize, category: Category, idx: usize, g: &GorRow) -> Result<i64> {
        let udo = g.udo.to_png()?;
        let moa = g.moa.to_png()?;
        let supports = g.supports.iter().map(|s| s.to_png()).collect::<odip_env::Result<Vec<_>>>()?;
        let path = self.path.clone();
        let e = sql(&path);
        let tx = self.conn.transaction().map_err(&e)?;
        let b = g.one_shot;
        let pk = g.pick.map(|p| [p.x0 as f64, p.y0 as f64, p.x1 as f64, p.y1 as f64]);
        tx.execute(
            "INSERT INTO gor (stage, category, idx, seed, attempts, resets, udo_png, moa_png, box_x0, box_y0, box_x1, box_y1,
                              pick_x0, pick_y0, pick_x1, pick_y1)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
            params![
                stage as i64,
                category.name(),
                idx as i64,
                g.seed as i64,
                g.attempts as i64,
                g.resets as i64,
                udo,
                moa,
                b.x0 as f64,
                b.y0 as f64,
                b.x1 as f64,
                b.y1 as f64,
                pk.map(|p| p[0]),
                pk.map(|p| p[1]),
                pk.map(|p| p[2]),
                pk.map(|p| p[3])
            ],
        )
        .map_err(&e)?;
        let id = tx.last_insert_rowid();
        for (v, png) in supports.iter().enumerate() {
            tx.execute("INSERT INTO support (gor_id, view, png) VALUES (?1, ?2, ?3)", params![id, v as i64, png]).map_err(&e)?;
        }
        if let Some(t) = &g.truth_json {
            tx.execute(
                "INSERT INTO truth (gor_id, udo_json, one_shot_iou, pick_iou) VALUES (?1, ?2, ?3, ?4)",
                params![id, t, g.one_shot_iou.map(|v| v as f64), g.pick_iou.map(|v| v as f64)],
            )
            .map_err(&e)?;
        }
        tx.commit().map_err(&e)?;
        Ok(id)
    }

    /// How many GORs are stored for `stage` and `category`.
    pub fn gor_count(&self, stage: usize, category: Category) -> Result<usize> {
        let n: i64 = self
            .conn
            .query_row("SELECT count(*) FROM gor WHERE stage = ?1 AND category = ?2", params![stage as i64, category.name()], |r| r.get(0))
            .map_err(self.err())?;
        Ok(n as usize)
    }

    /// Row counts of the `gor`, `support`, `truth`, `model`, `result` and `pseudo` tables.
    pub fn row_counts(&self) -> Result<[usize; 6]> {
        let mut out = [0; 6];
        for (i, t) in ["gor", "support", "truth", "model", "result", "pseudo"].iter().enumerate() {
            let n: i64 = self.conn.query_row(&format!("SELECT count(*) FROM {t}"), [], |r| r.get(0)).map_err(self.err())?;
            out[i] = n as usize;
        }
        Ok(out)
    }

    /// Every GOR with `stage <= max_stage` of the given categories, in id order, decoded.
    pub fn gors(&self, max_stage: usize, categories: &[Category]) -> Result<Vec<GorEntry>> {
        let mut st = self
            .conn
            .prepare(
                "SELECT id, stage, category, idx, seed, attempts, resets, udo_png, moa_png, box_x0, box_y0, box_x1, box_y1,
                        pick_x0, pick_y0, pick_x1, pick_y1
                 FROM gor WHERE stage <= ?1 ORDER BY id",
            )
            .map_err(self.err())?;
        let rows = st
            .query_map([max_stage as i64], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, i64>(4)?,
                    r.get::<_, i64>(5)?,
                    r.get::<_, i64>(6)?,
                    r.get::<_, Vec<u8>>(7)?,
                    r.get::<_, Vec<u8>>(8)?,
                    [r.get::<_, f64>(9)?, r.get::<_, f64>(10)?, r.get::<_, f64>(11)?, r.get::<_, f64>(12)?],
                    [r.get::<_, Option<f64>>(13)?, r.get::<_, Option<f64>>(14)?, r.get::<_, Option<f64>>(15)?, r.get::<_, Option<f64>>(16)?],
                ))
            })
            .map_err(self.err())?;
        let mut out = Vec::new();
        for row in rows {
            let (id, stage, cat, idx, seed, attempts, resets, udo, moa, b, pk) = row.map_err(self.err())?;
            let category = Category::from_name(&cat)?;
            if !categories.contains(&category) {
                continue;
            }
            out.push(GorEntry {
                id,
                stage: stage as usize,
                category,
                idx: idx as usize,
                seed: seed as u64,
                attempts: attempts as usize,
                resets: resets as usize,
                udo: decode_png(&udo)?,
                moa: decode_png(&moa)?,
                one_shot: PixelBox { x0: b[0] as f32, y0: b[1] as f32, x1: b[2] as f32, y1: b[3] as f32 },
                pick: match pk {
                    [Some(x0), Some(y0), Some(x1), Some(y1)] => Some(PixelBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32, y1: y1 as f32 }),
                    _ => None,
                },
                supports: self.supports_of(id)?,
            });
        }
        Ok(out)
    }

    fn supports_of(&self, gor_id: i64) -> Result<Vec<RgbImage>> {
        let mut st = self.conn.prepare_cached("SELECT png FROM support WHERE gor_id = ?1 ORDER BY view").map_err(self.err())?;
        let pngs: Vec<Vec<u8>> = st.query_map([gor_id], |r| r.get(0)).map_err(self.err())?.collect::<std::result::Result<_, _>>().map_err(self.err())?;
        pngs.iter().map(|p| decode_png(p)).collect()
    }

    /// Evaluation only: the stored ground truth (JSON) of a GOR's UDO image.
    pub fn udo_truth(&self, gor_id: i64) -> Result<Option<String>> {
        self.conn.query_row("SELECT udo_json FROM truth WHERE gor_id = ?1", [gor_id], |r| r.get(0)).optional().map_err(self.err())
    }

    /// Evaluation only: the one-shot boxes' IoUs against the ground truth.
    pub fn one_shot_ious(&self) -> Result<Vec<f32>> {
        self.truth_ious("one_shot_iou")
    }

    /// How many GORs have a pick box.
    pub fn pick_box_count(&self) -> Result<usize> {
        let n: i64 = self.conn.query_row("SELECT count(*) FROM gor WHERE pick_x0 IS NOT NULL", [], |r| r.get(0)).map_err(self.err())?;
        Ok(n as usize)
    }

    /// Evaluation only: the pick boxes' IoUs against the ground truth (GORs with a pick box).
    pub fn pick_ious(&self) -> Result<Vec<f32>> {
        self.truth_ious("pick_iou")
    }

    /// The non-null values of an IoU column of `truth`, in GOR order.
    fn truth_ious(&self, column: &str) -> Result<Vec<f32>> {
        let mut st = self.conn.prepare(&format!("SELECT {column} FROM truth WHERE {column} IS NOT NULL ORDER BY gor_id")).map_err(self.err())?;
        let v: Vec<f64> = st.query_map([], |r| r.get(0)).map_err(self.err())?.collect::<std::result::Result<_, _>>().map_err(self.err())?;
        Ok(v.into_iter().map(|x| x as f32).collect())
    }

    /// The weights stored under `name`.
    pub fn model(&self, name: &str) -> Result<Option<Vec<u8>>> {
        self.conn.query_row("SELECT weights FROM model WHERE name = ?1", [name], |r| r.get(0)).optional().map_err(self.err())
    }

    pub fn put_model(&mut self, name: &str, weights: &[u8]) -> Result<()> {
        self.conn.execute("INSERT OR REPLACE INTO model (name, weights) VALUES (?1, ?2)", params![name, weights]).map_err(self.err())?;
        Ok(())
    }

    /// A finished result (round or baseline) stored under `name`.
    pub fn result<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>> {
        let s: Option<String> = self.conn.query_row("SELECT json FROM result WHERE name = ?1", [name], |r| r.get(0)).optional().map_err(self.err())?;
        s.map(|s| serde_json::from_str(&s).map_err(|e| AgentError::Data(format!("{}: result {name}: {e}", self.path.display())))).transpose()
    }

    /// Every stored result whose name starts with `prefix`, in name order.
    pub fn results_with_prefix(&self, prefix: &str) -> Result<Vec<(String, serde_json::Value)>> {
        let mut st = self.conn.prepare("SELECT name, json FROM result WHERE substr(name, 1, ?2) = ?1 ORDER BY name").map_err(self.err())?;
        let rows: Vec<(String, String)> = st
            .query_map(params![prefix, prefix.len() as i64], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(self.err())?
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        rows.into_iter().map(|(n, j)| serde_json::from_str(&j).map(|v| (n.clone(), v)).map_err(|e| AgentError::Data(format!("result {n}: {e}")))).collect()
    }

    /// Stores a finished round in one transaction: its model, its pseudo-labels
    /// (`(gor id, JSON)`) and its result, so a resume never sees half a round.
    pub fn finish_round<T: Serialize>(&mut self, name: &str, weights: &[u8], pseudo: &[(i64, String)], result: &T) -> Result<()> {
        let json = serde_json::to_string(result).map_err(|e| AgentError::Data(e.to_string()))?;
        let path = self.path.clone();
        let e = sql(&path);
        let tx = self.conn.transaction().map_err(&e)?;
        tx.execute("INSERT OR REPLACE INTO model (name, weights) VALUES (?1, ?2)", params![name, weights]).map_err(&e)?;
        tx.execute("DELETE FROM pseudo WHERE name = ?1", [name]).map_err(&e)?;
        for (id, p) in pseudo {
            tx.execute("INSERT INTO pseudo (name, gor_id, json) VALUES (?1, ?2, ?3)", params![name, id, p]).map_err(&e)?;
        }
        tx.execute("INSERT OR REPLACE INTO result (name, json) VALUES (?1, ?2)", params![name, json]).map_err(&e)?;
        tx.commit().map_err(&e)?;
        Ok(())
    }

    /// Stores a result without a model (baselines).
    pub fn put_result<T: Serialize>(&mut self, name: &str, result: &T) -> Result<()> {
        let json = serde_json::to_string(result).map_err(|e| AgentError::Data(e.to_string()))?;
        self.conn.execute("INSERT OR REPLACE INTO result (name, json) VALUES (?1, ?2)", params![name, json]).map_err(self.err())?;
        Ok(())
    }

    /// The pseudo-labels stored by round `name`, by GOR id.
    pub fn pseudo(&self, name: &str) -> Result<Vec<(i64, String)>> {
        let mut st = self.conn.prepare("SELECT gor_id, json FROM pseudo WHERE name = ?1 ORDER BY gor_id").map_err(self.err())?;
        let v = st.query_map([name], |r| Ok((r.get(0)?, r.get(1)?))).map_err(self.err())?.collect::<std::result::Result<_, _>>().map_err(self.err())?;
        Ok(v)
    }

    /// A SHA-256 over the collected data (GOR rows with their images and boxes, and the
    /// supports), in id order: equal hashes mean equal databases `D_UDO`, `D_MOA`, `D_Support`.
    pub fn content_hash(&self) -> Result<String> {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let mut st = self
            .conn
            .prepare("SELECT id, stage, category, idx, seed, udo_png, moa_png, box_x0, box_y0, box_x1, box_y1, pick_x0, pick_y0, pick_x1, pick_y1 FROM gor ORDER BY id")
            .map_err(self.err())?;
        let mut rows = st.query([]).map_err(self.err())?;
        while let Some(r) = rows.next().map_err(self.err())? {
            for i in [0usize, 1, 3, 4] {
                h.update(r.get::<_, i64>(i).map_err(self.err())?.to_le_bytes());
            }
            h.update(r.get::<_, String>(2).map_err(self.err())?.as_bytes());
            h.update(r.get::<_, Vec<u8>>(5).map_err(self.err())?);
            h.update(r.get::<_, Vec<u8>>(6).map_err(self.err())?);
            for i in 7..11 {
                h.update(r.get::<_, f64>(i).map_err(self.err())?.to_le_bytes());
            }
            for i in 11..15 {
                h.update(r.get::<_, Option<f64>>(i).map_err(self.err())?.map_or([0xff; 8], f64::to_le_bytes));
            }
        }
        let mut st = self.conn.prepare("SELECT gor_id, view, png FROM support ORDER BY gor_id, view").map_err(self.err())?;
        let mut rows = st.query([]).map_err(self.err())?;
        while let Some(r) = rows.next().map_err(self.err())? {
            h.update(r.get::<_, i64>(0).map_err(self.err())?.to_le_bytes());
            h.update(r.get::<_, i64>(1).map_err(self.err())?.to_le_bytes());
            h.update(r.get::<_, Vec<u8>>(2).map_err(self.err())?);
        }
        Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new_gor(img: &RgbImage, sup: &[RgbImage], idx: usize) -> GorRow {
        GorRow {
            seed: 9,
            attempts: 1,
            resets: 0,
            udo: img.clone(),
            moa: img.clone(),
            one_shot: PixelBox { x0: 1.0, y0: 2.0, x1: 5.0, y1: 6.0 },
            pick: (idx == 0).then_some(PixelBox { x0: 0.0, y0: 1.0, x1: 3.0, y1: 4.0 }),
            supports: sup.to_vec(),
            truth_json: Some("[]".into()),
            one_shot_iou: Some(0.9),
            pick_iou: Some(0.8),
        }
    }

    #[test]
    fn round_trip_resume_and_refusals() {
        let dir = std::env::temp_dir().join(format!("odip-db-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("run.db");
        let img = RgbImage::filled(8, 6, [10, 20, 30]);
        let sup = vec![RgbImage::filled(4, 4, [1, 2, 3]); 2];
        {
            let mut db = Database::open(&p, "{\"name\":\"a\"}").unwrap();
            db.insert_gor(1, Category::Cube, 0, &new_gor(&img, &sup, 0)).unwrap();
            // the same (stage, category, idx) twice is refused, and nothing half-written stays
            assert!(db.insert_gor(1, Category::Cube, 0, &new_gor(&img, &sup, 0)).is_err());
            assert_eq!(db.row_counts().unwrap()[..3], [1, 2, 1]);
        }
        let db = Database::open(&p, "{\"name\":\"a\"}").unwrap();
        // one open run per file: a second is refused while the first lives
        let e = Database::open(&p, "{\"name\":\"a\"}").err().unwrap();
        assert!(matches!(e, AgentError::Busy(_)) && e.to_string().contains("in use by this process"), "{e}");
        assert_eq!(db.gor_count(1, Category::Cube).unwrap(), 1);
        let g = &db.gors(1, &[Category::Cube]).unwrap()[0];
        assert_eq!((g.udo.data.clone(), g.supports.len(), g.one_shot.x1), (img.data.clone(), 2, 5.0));
        assert_eq!(g.pick, Some(PixelBox { x0: 0.0, y0: 1.0, x1: 3.0, y1: 4.0 }));
        let h = db.content_hash().unwrap();
        assert_eq!(h.len(), 64);
        drop(db);
        // another protocol
        let e = Database::open(&p, "{\"name\":\"b\"}").err().unwrap().to_string();
        assert!(e.contains("another protocol") && e.contains("\"a\""), "{e}");
        // the same name with other settings: the differing ones are named
        let e = Database::open(&p, "{\"name\":\"a\",\"lr\":1}").err().unwrap().to_string();
        assert!(e.contains("other settings: lr;"), "{e}");
        // the same settings written otherwise: none is named
        let e = Database::open(&p, "{ \"name\": \"a\" }").err().unwrap().to_string();
        assert!(e.contains("none at the top level, the text differs"), "{e}");
        // a corrupt file, and a foreign SQLite file
        let bad = dir.join("bad.db");
        std::fs::write(&bad, b"this is not a database at all, just text that is long enough to look like a header").unwrap();
        let e = Database::open(&bad, "{}").err().unwrap().to_string();
        assert!(e.contains("bad.db") && e.contains("not an odip run database"), "{e}");
        let foreign = dir.join("foreign.db");
        Connection::open(&foreign).unwrap().execute_batch("CREATE TABLE t (x INTEGER);").unwrap();
        let e = Database::open(&foreign, "{}").err().unwrap().to_string();
        assert!(e.contains("not an odip run database"), "{e}");
        // a first open killed before its schema committed leaves an empty SQLite file:
        // the same command starts it afresh instead of refusing it
        let empty = dir.join("empty.db");
        Connection::open(&empty).unwrap().pragma_update(None, "journal_mode", "WAL").unwrap();
        assert!(std::fs::metadata(&empty).unwrap().len() > 0);
        let mut db = Database::open(&empty, "{}").unwrap();
        db.pin_meta("grasp_policy", "top-down").unwrap();
        db.pin_meta("grasp_policy", "top-down").unwrap();
        let e = db.pin_meta("grasp_policy", "random").unwrap_err().to_string();
        assert!(e.contains("\"top-down\"") && e.contains("\"random\""), "{e}");
        // a GOR setting: pinned on a run without GORs, refused when GORs predate it
        db.pin_gor_meta("retry_radius", "0.04").unwrap();
        db.pin_gor_meta("retry_radius", "0.04").unwrap();
        assert!(db.pin_gor_meta("retry_radius", "0").is_err());
        db.insert_gor(1, Category::Cube, 0, &new_gor(&img, &sup, 0)).unwrap();
        db.pin_gor_meta("retry_radius", "0.04").unwrap();
        let e = db.pin_gor_meta("other_rule", "x").unwrap_err().to_string();
        assert!(e.contains("other_rule") && e.contains("empty.db") && e.contains("another --out"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
