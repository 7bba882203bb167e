//! BOP dataset files (bop_toolkit's docs/bop_datasets_format.md): JSON readers and writers
//! that check every field and name the file and the field when something is wrong.
//!
//! Units are the BOP ones: millimetres, OpenCV camera frame (x right, y down, z forward).

use crate::error::{CoreError, Result};
use nalgebra::{Matrix3, Matrix4, Vector3};
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::Path;

/// `camera.json` of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub depth_scale: f64,
}

/// One entry of `scene_camera.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneCamera {
    pub cam_k: Matrix3<f64>,
    pub depth_scale: f64,
    /// World-to-camera rotation; every image of a binsight dataset has it.
    pub r_w2c: Option<Matrix3<f64>>,
    pub t_w2c: Option<Vector3<f64>>,
}

/// One entry of the list for an image in `scene_gt.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct GtPose {
    pub r_m2c: Matrix3<f64>,
    pub t_m2c: Vector3<f64>,
    pub obj_id: u32,
}

/// One entry of the list for an image in `scene_gt_info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct GtInfo {
    pub bbox_obj: [i64; 4],
    pub bbox_visib: [i64; 4],
    pub px_count_all: u64,
    pub px_count_valid: u64,
    pub px_count_visib: u64,
    pub visib_fract: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSymmetry {
    pub axis: Vector3<f64>,
    pub offset: Vector3<f64>,
}

/// One entry of `models_info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    pub diameter: f64,
    pub min: [f64; 3],
    pub size: [f64; 3],
    pub symmetries_discrete: Vec<Matrix4<f64>>,
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

/// One row of a BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    pub score: f64,
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub time: f64,
}

// ---------------------------------------------------------------------------------------------
// Reading helpers

fn read_text(path: &Path) -> Result<String> {
    let name = path.display().to_string();
    if !path.exists() {
        return Err(CoreError::missing(name));
    }
    fs::read_to_string(path).map_err(|e| CoreError::io(name, e))
}

fn read_json(path: &Path) -> Result<Value> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| {
        let what = if e.is_eof() {
            "truncated JSON"
        } else {
            "malformed JSON"
        };
        CoreError::format(path.display().to_string(), "", format!("{what}: {e}"))
    })
}

/// Context for field errors: the file and the path of the field inside it.
struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: &str, msg: impl std::fmt::Display) -> CoreError {
        CoreError::format(self.file, field, msg)
    }

    fn object<'v>(&self, v: &'v Value, field: &str) -> Result<&'v Map<String, Value>> {
        v.as_object()
            .ok_or_else(|| self.err(field, format!("expected an object, got {}", kind(v))))
    }

    fn get<'v>(&self, obj: &'v Map<String, Value>, key: &str, field: &str) -> Result<&'v Value> {
        obj.get(key)
            .ok_or_else(|| self.err(&format!("{field}.{key}"), "missing"))
    }

    fn number(&self, v: &Value, field: &str) -> Result<f64> {
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(field, format!("expected a number, got {}", kind(v))))?;
        if !x.is_finite() {
            return Err(self.err(field, "not finite"));
        }
        Ok(x)
    }

    fn uint(&self, v: &Value, field: &str) -> Result<u64> {
        v.as_u64().ok_or_else(|| {
            self.err(
                field,
                format!("expected a non-negative integer, got {}", short(v)),
            )
        })
    }

    fn numbers(&self, v: &Value, field: &str, n: usize) -> Result<Vec<f64>> {
        let arr = v
            .as_array()
            .ok_or_else(|| self.err(field, format!("expected {n} numbers, got {}", kind(v))))?;
        if arr.len() != n {
            return Err(self.err(field, format!("expected {n} numbers, got {}", arr.len())));
        }
        arr.iter()
            .enumerate()
            .map(|(i, x)| self.number(x, &format!("{field}[{i}]")))
            .collect()
    }

    fn mat3(&self, v: &Value, field: &str) -> Result<Matrix3<f64>> {
        // BOP stores 3x3 matrices row-major.
        Ok(Matrix3::from_row_slice(&self.numbers(v, field, 9)?))
    }

    fn vec3(&self, v: &Value, field: &str) -> Result<Vector3<f64>> {
        Ok(Vector3::from_row_slice(&self.numbers(v, field, 3)?))
    }

    fn int_key(&self, key: &str, field: &str) -> Result<u32> {
        key.parse::<u32>().map_err(|_| {
            self.err(
                field,
                format!("key '{key}' is not a non-negative integer id"),
            )
        })
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 40 {
        format!("{}...", &s[..40])
    } else {
        s
    }
}

/// The map of integer-keyed entries at the top of scene_* files.
fn id_map<'v>(ctx: &Ctx, root: &'v Value) -> Result<Vec<(u32, &'v Value)>> {
    let obj = ctx.object(root, "")?;
    let mut out = Vec::with_capacity(obj.len());
    for (k, v) in obj {
        out.push((ctx.int_key(k, k)?, v));
    }
    out.sort_by_key(|(k, _)| *k);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Readers

pub fn read_camera(path: &Path) -> Result<Camera> {
    let file = path.display().to_string();
    let ctx = Ctx { file: &file };
    let root = read_json(path)?;
    let obj = ctx.object(&root, "")?;
    let num = |key: &str| -> Result<f64> { ctx.number(ctx.get(obj, key, "")?, key) };
    let dim = |key: &str| -> Result<u32> {
        let v = ctx.uint(ctx.get(obj, key, "")?, key)?;
        if v == 0 || v > 1 << 16 {
            return Err(ctx.err(key, format!("image size {v} out of range 1..65536")));
        }
        Ok(v as u32)
    };
    let cam = Camera {
        width: dim("width")?,
        height: dim("height")?,
        fx: num("fx")?,
        fy: num("fy")?,
        cx: num("cx")?,
        cy: num("cy")?,
        depth_scale: num("depth_scale")?,
    };
    if cam.fx <= 0.0 || cam.fy <= 0.0 {
        return Err(ctx.err("fx", "focal lengths must be positive"));
    }
    if cam.depth_scale <= 0.0 {
        return Err(ctx.err("depth_scale", "must be positive"));
    }
    Ok(cam)
}

pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, SceneCamera>> {
    let file = path.display().to_string();
    let ctx = Ctx { file: &file };
    let root = read_json(path)?;
    let mut out = BTreeMap::new();
    for (id, v) in id_map(&ctx, &root)? {
        let f = id.to_string();
        let obj = ctx.object(v, &f)?;
        let cam_k = ctx.mat3(ctx.get(obj, "cam_K", &f)?, &format!("{f}.cam_K"))?;
        let depth_scale = match obj.get("depth_scale") {
            Some(v) => ctx.number(v, &format!("{f}.depth_scale"))?,
            None => 1.0,
        };
        if depth_scale <= 0.0 {
            return Err(ctx.err(&format!("{f}.depth_scale"), "must be positive"));
        }
        let r_w2c = match obj.get("cam_R_w2c") {
            Some(v) => Some(ctx.mat3(v, &format!("{f}.cam_R_w2c"))?),
            None => None,
        };
        let t_w2c = match obj.get("cam_t_w2c") {
            Some(v) => Some(ctx.vec3(v, &format!("{f}.cam_t_w2c"))?),
            None => None,
        };
        if r_w2c.is_some() != t_w2c.is_some() {
            return Err(ctx.err(&f, "cam_R_w2c and cam_t_w2c must be given together"));
        }
        if let Some(r) = &r_w2c {
            check_rotation(&ctx, r, &format!("{f}.cam_R_w2c"))?;
        }
        out.insert(
            id,
            SceneCamera {
                cam_k,
                depth_scale,
                r_w2c,
                t_w2c,
            },
        );
    }
    Ok(out)
}

fn check_rotation(ctx: &Ctx, r: &Matrix3<f64>, field: &str) -> Result<()> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-4 || r.determinant() < 0.0 {
        return Err(ctx.err(field, "not a rotation matrix (R^T R != I or det < 0)"));
    }
    Ok(())
}

pub fn read_scene_gt(path: &Path) -> Result<BTreeMap<u32, Vec<GtPose>>> {
    let file = path.display().to_string();
    let ctx = Ctx { file: &file };
    let root = read_json(path)?;
    let mut out = BTreeMap::new();
    for (id, v) in id_map(&ctx, &root)? {
        let arr = v
            .as_array()
            .ok_or_else(|| ctx.err(&id.to_string(), "expected a list of poses"))?;
        let mut poses = Vec::with_capacity(arr.len());
        for (i, p) in arr.iter().enumerate() {
            let f = format!("{id}[{i}]");
            let obj = ctx.object(p, &f)?;
            let r_m2c = ctx.mat3(ctx.get(obj, "cam_R_m2c", &f)?, &format!("{f}.cam_R_m2c"))?;
            check_rotation(&ctx, &r_m2c, &format!("{f}.cam_R_m2c"))?;
            let t_m2c = ctx.vec3(ctx.get(obj, "cam_t_m2c", &f)?, &format!("{f}.cam_t_m2c"))?;
            let obj_id = ctx.uint(ctx.get(obj, "obj_id", &f)?, &format!("{f}.obj_id"))? as u32;
            poses.push(GtPose {
                r_m2c,
                t_m2c,
                obj_id,
            });
        }
        out.insert(id, poses);
    }
    Ok(out)
}

pub fn read_scene_gt_info(path: &Path) -> Result<BTreeMap<u32, Vec<GtInfo>>> {
    let file = path.display().to_string();
    let ctx = Ctx { file: &file };
    let root = read_json(path)?;
    let mut out = BTreeMap::new();
    for (id, v) in id_map(&ctx, &root)? {
        let arr = v
            .as_array()
            .ok_or_else(|| ctx.err(&id.to_string(), "expected a list of entries"))?;
        let mut infos = Vec::with_capacity(arr.len());
        for (i, p) in arr.iter().enumerate() {
            let f = format!("{id}[{i}]");
            let obj = ctx.object(p, &f)?;
            let bbox = |key: &str| -> Result<[i64; 4]> {
                let fld = format!("{f}.{key}");
                let v = ctx.numbers(ctx.get(obj, key, &f)?, &fld, 4)?;
                if v.iter().any(|x| x.fract() != 0.0) {
                    return Err(ctx.err(&fld, "expected integers"));
                }
                Ok([v[0] as i64, v[1] as i64, v[2] as i64, v[3] as i64])
            };
            let count = |key: &str| -> Result<u64> {
                ctx.uint(ctx.get(obj, key, &f)?, &format!("{f}.{key}"))
            };
            let visib_fract = ctx.number(
                ctx.get(obj, "visib_fract", &f)?,
                &format!("{f}.visib_fract"),
            )?;
            if !(0.0..=1.0).contains(&visib_fract) {
                return Err(ctx.err(&format!("{f}.visib_fract"), "outside [0, 1]"));
            }
            infos.push(GtInfo {
                bbox_obj: bbox("bbox_obj")?,
                bbox_visib: bbox("bbox_visib")?,
                px_count_all: count("px_count_all")?,
                px_count_valid: count("px_count_valid")?,
                px_count_visib: count("px_count_visib")?,
                visib_fract,
            });
        }
        out.insert(id, infos);
    }
    Ok(out)
}

pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>> {
    let file = path.display().to_string();
    let ctx = Ctx { file: &file };
    let root = read_json(path)?;
    let mut out = BTreeMap::new();
    for (id, v) in id_map(&ctx, &root)? {
        let f = id.to_string();
        let obj = ctx.object(v, &f)?;
        let num = |key: &str| -> Result<f64> {
            ctx.number(ctx.get(obj, key, &f)?, &format!("{f}.{key}"))
        };
        let diameter = num("diameter")?;
        if diameter <= 0.0 {
            return Err(ctx.err(&format!("{f}.diameter"), "must be positive"));
        }
        let mut symmetries_discrete = Vec::new();
        if let Some(list) = obj.get("symmetries_discrete") {
            let arr = list
                .as_array()
                .ok_or_else(|| ctx.err(&format!("{f}.symmetries_discrete"), "expected a list"))?;
            for (i, m) in arr.iter().enumerate() {
                let fld = format!("{f}.symmetries_discrete[{i}]");
                symmetries_discrete.push(Matrix4::from_row_slice(&ctx.numbers(m, &fld, 16)?));
            }
        }
        let mut symmetries_continuous = Vec::new();
        if let Some(list) = obj.get("symmetries_continuous") {
            let arr = list
                .as_array()
                .ok_or_else(|| ctx.err(&format!("{f}.symmetries_continuous"), "expected a list"))?;
            for (i, s) in arr.iter().enumerate() {
                let fld = format!("{f}.symmetries_continuous[{i}]");
                let so = ctx.object(s, &fld)?;
                let axis = ctx.vec3(ctx.get(so, "axis", &fld)?, &format!("{fld}.axis"))?;
                if axis.norm() < 1e-9 {
                    return Err(ctx.err(&format!("{fld}.axis"), "zero axis"));
                }
                let offset = ctx.vec3(ctx.get(so, "offset", &fld)?, &format!("{fld}.offset"))?;
                symmetries_continuous.push(ContinuousSymmetry { axis, offset });
            }
        }
        out.insert(
            id,
            ModelInfo {
                diameter,
                min: [num("min_x")?, num("min_y")?, num("min_z")?],
                size: [num("size_x")?, num("size_y")?, num("size_z")?],
                symmetries_discrete,
                symmetries_continuous,
            },
        );
    }
    Ok(out)
}

pub fn read_results_csv(path: &Path) -> Result<Vec<ResultRow>> {
    let file = path.display().to_string();
    let text = read_text(path)?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .ok_or_else(|| CoreError::format(&file, "header", "empty file"))?;
    let expected = "scene_id,im_id,obj_id,score,R,t,time";
    if header.trim() != expected {
        return Err(CoreError::format(
            &file,
            "header",
            format!("expected '{expected}', got '{}'", header.trim()),
        ));
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let row = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 7 {
            return Err(CoreError::format(
                &file,
                format!("line {row}"),
                format!("expected 7 columns, got {}", cols.len()),
            ));
        }
        let field = |name: &str| format!("line {row}.{name}");
        let int = |c: usize, name: &str| -> Result<u32> {
            cols[c]
                .trim()
                .parse::<u32>()
                .map_err(|_| CoreError::format(&file, field(name), "not an integer"))
        };
        let float = |s: &str, name: &str| -> Result<f64> {
            let x = s
                .trim()
                .parse::<f64>()
                .map_err(|_| CoreError::format(&file, field(name), "not a number"))?;
            if !x.is_finite() {
                return Err(CoreError::format(&file, field(name), "not finite"));
            }
            Ok(x)
        };
        let floats = |c: usize, name: &str, n: usize| -> Result<Vec<f64>> {
            let v: Vec<&str> = cols[c].split_whitespace().collect();
            if v.len() != n {
                return Err(CoreError::format(
                    &file,
                    field(name),
                    format!("expected {n} numbers, got {}", v.len()),
                ));
            }
            v.iter().map(|s| float(s, name)).collect()
        };
        rows.push(ResultRow {
            scene_id: int(0, "scene_id")?,
            im_id: int(1, "im_id")?,
            obj_id: int(2, "obj_id")?,
            score: float(cols[3], "score")?,
            r: Matrix3::from_row_slice(&floats(4, "R", 9)?),
            t: Vector3::from_row_slice(&floats(5, "t", 3)?),
            time: float(cols[6], "time")?,
        });
    }
    Ok(rows)
}

// ---------------------------------------------------------------------------------------------
// Writers (atomic: a temporary file in the same folder, then a rename)

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.display().to_string();
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    let file_name = path
        .file_name()
        .ok_or_else(|| CoreError::io(&name, "not a file path"))?
        .to_string_lossy()
        .to_string();
    let tmp = match dir {
        Some(d) => d.join(format!(".{file_name}.tmp{}", std::process::id())),
        None => Path::new(&format!(".{file_name}.tmp{}", std::process::id())).to_path_buf(),
    };
    let write = || -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = fs::remove_file(&tmp);
        CoreError::io(name, e)
    })
}

fn mat3_row_major(m: &Matrix3<f64>) -> Vec<f64> {
    (0..3)
        .flat_map(|r| (0..3).map(move |c| m[(r, c)]))
        .collect()
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v)
        .map_err(|e| CoreError::io(path.display().to_string(), e))?;
    write_atomic(path, text.as_bytes())
}

pub fn write_camera(path: &Path, cam: &Camera) -> Result<()> {
    let v = serde_json::json!({
        "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy,
        "cx": cam.cx, "cy": cam.cy, "depth_scale": cam.depth_scale,
    });
    write_json(path, &v)
}

pub fn write_scene_camera(path: &Path, cams: &BTreeMap<u32, SceneCamera>) -> Result<()> {
    let mut root = Map::new();
    for (id, c) in cams {
        let mut o = Map::new();
        o.insert("cam_K".into(), serde_json::json!(mat3_row_major(&c.cam_k)));
        o.insert("depth_scale".into(), serde_json::json!(c.depth_scale));
        if let (Some(r), Some(t)) = (&c.r_w2c, &c.t_w2c) {
            o.insert("cam_R_w2c".into(), serde_json::json!(mat3_row_major(r)));
            o.insert("cam_t_w2c".into(), serde_json::json!([t.x, t.y, t.z]));
        }
        root.insert(id.to_string(), Value::Object(o));
    }
    write_json(path, &Value::Object(root))
}

pub fn write_scene_gt(path: &Path, gt: &BTreeMap<u32, Vec<GtPose>>) -> Result<()> {
    let mut root = Map::new();
    for (id, poses) in gt {
        let list: Vec<Value> = poses
            .iter()
            .map(|p| {
                serde_json::json!({
                    "cam_R_m2c": mat3_row_major(&p.r_m2c),
                    "cam_t_m2c": [p.t_m2c.x, p.t_m2c.y, p.t_m2c.z],
                    "obj_id": p.obj_id,
                })
            })
            .collect();
        root.insert(id.to_string(), Value::Array(list));
    }
    write_json(path, &Value::Object(root))
}

pub fn write_scene_gt_info(path: &Path, info: &BTreeMap<u32, Vec<GtInfo>>) -> Result<()> {
    let mut root = Map::new();
    for (id, entries) in info {
        let list: Vec<Value> = entries
            .iter()
            .map(|e| {
                serde_json::json!({
                    "bbox_obj": e.bbox_obj, "bbox_visib": e.bbox_visib,
                    "px_count_all": e.px_count_all, "px_count_valid": e.px_count_valid,
                    "px_count_visib": e.px_count_visib, "visib_fract": e.visib_fract,
                })
            })
            .collect();
        root.insert(id.to_string(), Value::Array(list));
    }
    write_json(path, &Value::Object(root))
}

pub fn write_results_csv(path: &Path, rows: &[ResultRow]) -> Result<()> {
    let mut s = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    for r in rows {
        let rs: Vec<String> = mat3_row_major(&r.r)
            .iter()
            .map(|x| format!("{x}"))
            .collect();
        s.push_str(&format!(
            "{},{},{},{},{},{} {} {},{}\n",
            r.scene_id,
            r.im_id,
            r.obj_id,
            r.score,
            rs.join(" "),
            r.t.x,
            r.t.y,
            r.t.z,
            r.time
        ));
    }
    write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn scene_camera_round_trip_keeps_values() {
        let d = tmp();
        let p = d.path().join("scene_camera.json");
        let mut m = BTreeMap::new();
        let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
        m.insert(
            3,
            SceneCamera {
                cam_k: Matrix3::new(1083.0, 0.0, 320.0, 0.0, 1083.0, 256.0, 0.0, 0.0, 1.0),
                depth_scale: 0.1,
                r_w2c: Some(r),
                t_w2c: Some(Vector3::new(1.5, -2.25, 700.125)),
            },
        );
        write_scene_camera(&p, &m).unwrap();
        assert_eq!(read_scene_camera(&p).unwrap(), m);
    }

    #[test]
    fn truncated_json_names_the_file() {
        let d = tmp();
        let p = d.path().join("scene_gt.json");
        fs::write(&p, "{\"0\": [{\"cam_R_m2c\": [1, 0").unwrap();
        let e = read_scene_gt(&p).unwrap_err();
        assert!(e.to_string().contains("scene_gt.json"));
        assert!(e.to_string().contains("truncated"));
    }

    #[test]
    fn wrong_array_length_names_the_field() {
        let d = tmp();
        let p = d.path().join("scene_camera.json");
        fs::write(
            &p,
            r#"{"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0], "depth_scale": 1}}"#,
        )
        .unwrap();
        let e = read_scene_camera(&p).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("0.cam_K"));
        assert!(e.msg.contains("expected 9 numbers, got 8"));
    }

    #[test]
    fn missing_file_is_missing_kind() {
        let e = read_camera(Path::new("/nonexistent/camera.json")).unwrap_err();
        assert_eq!(e.kind, crate::error::ErrorKind::Missing);
    }

    #[test]
    fn results_csv_round_trip() {
        let d = tmp();
        let p = d.path().join("res.csv");
        let rows = vec![ResultRow {
            scene_id: 1,
            im_id: 0,
            obj_id: 1,
            score: 0.75,
            r: Matrix3::identity(),
            t: Vector3::new(1.0, 2.0, 3.5),
            time: 0.25,
        }];
        write_results_csv(&p, &rows).unwrap();
        assert_eq!(read_results_csv(&p).unwrap(), rows);
    }
}
