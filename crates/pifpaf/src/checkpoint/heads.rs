//! The head metas of a checkpoint as typed [`HeadMeta`]s, converted at the boundary:
//! openpifpaf's 1-based skeletons become 0-based, and its load-time defaults are applied. The
//! single-image heads of tracking networks (`TSingleImageCif`, `TSingleImageCaf`) read as
//! [`HeadMeta::Cif`] and [`HeadMeta::Caf`]; a `Tcaf` keeps its single-frame keypoints.

use std::path::Path;

use serde_json::Value as Json;

#[cfg(doc)]
use super::Checkpoint;
use crate::headmeta::{CafMeta, CifMeta, HeadMeta, Strides, TcafMeta};
use crate::metadata::Connection;
use crate::{Error, Result};

/// The head metas `metas` (JSON as [`Checkpoint::head_metas`] gives them) of the network saved
/// in `path`, whose base network has output stride `net_stride`, as typed [`HeadMeta`]s, in
/// `head_nets` order, as the decoder and network read them.
///
/// Applies openpifpaf's `model_migration` defaults: a CIF without `score_weights` weighs its
/// first three keypoints 3x, and `base_stride` comes from the base network.
pub fn typed(metas: &[Json], net_stride: Option<u64>, path: &Path) -> Result<Vec<HeadMeta>> {
    metas
        .iter()
        .enumerate()
        .map(|(i, json)| {
            head_meta(json, net_stride)
                .map_err(|reason| Error::Checkpoint { path: path.to_owned(), reason: format!("head {i}: {reason}") })
        })
        .collect()
}

/// `meta` as openpifpaf saves a head meta (its dataclass fields plus `"class"`; 1-based
/// skeletons): the inverse of [`typed`], for networks built by pifpaf.
pub fn untyped(meta: &HeadMeta) -> Json {
    let one_based = |skeleton: &[Connection]| skeleton.iter().map(|&(a, b)| [a + 1, b + 1]).collect::<Vec<_>>();
    let strides = meta.strides();
    match meta {
        HeadMeta::Cif(m) => serde_json::json!({
            "class": "Cif",
            "name": m.name,
            "dataset": m.dataset,
            "keypoints": m.keypoints,
            "sigmas": m.sigmas,
            "pose": m.pose,
            "draw_skeleton": one_based(&m.draw_skeleton),
            "score_weights": m.score_weights,
            "base_stride": strides.base(),
            "upsample_stride": strides.upsample(),
        }),
        HeadMeta::Caf(m) => serde_json::json!({
            "class": "Caf",
            "name": m.name,
            "dataset": m.dataset,
            "keypoints": m.keypoints,
            "sigmas": m.sigmas,
            "skeleton": one_based(&m.skeleton),
            "base_stride": strides.base(),
            "upsample_stride": strides.upsample(),
        }),
        HeadMeta::Tcaf(m) => serde_json::json!({
            "class": "Tcaf",
            "name": m.name,
            "dataset": m.dataset,
            "keypoints_single_frame": m.keypoints,
            "sigmas_single_frame": m.sigmas,
            "base_stride": strides.base(),
            "upsample_stride": strides.upsample(),
        }),
    }
}

fn head_meta(json: &Json, net_stride: Option<u64>) -> std::result::Result<HeadMeta, String> {
    let class = json["class"].as_str().ok_or("no class")?;
    let name = string(json, "name")?;
    let dataset = string(json, "dataset")?;
    // A Tcaf's keypoints and sigmas are those of both frames; it is built from one frame's.
    let single_frame = |key: &str| if class == "Tcaf" { format!("{key}_single_frame") } else { key.to_owned() };
    let keypoints: Vec<String> = list(json, &single_frame("keypoints"))?
        .iter()
        .map(|k| k.as_str().map(str::to_owned).ok_or("a keypoint name is not a string"))
        .collect::<std::result::Result<_, _>>()?;
    let n = keypoints.len();
    if n == 0 {
        return Err("no keypoints".into());
    }
    let sigmas = floats(json, &single_frame("sigmas"), n)?;
    let stride = |key: &str, fallback: Option<u64>| -> std::result::Result<usize, String> {
        let value = json[key].as_u64().filter(|&s| s > 0).or(fallback);
        value.and_then(|s| usize::try_from(s).ok()).ok_or(format!("{key} is not a positive integer"))
    };
    let base = stride("base_stride", net_stride)?;
    let strides = Strides::new(base, stride("upsample_stride", None)?).map_err(|e| e.to_string())?;
    if let Some(offsets) = json["derived"]["vector_offsets"].as_array()
        && offsets.iter().any(|o| o.as_bool() != Some(true))
    {
        return Err(format!("{class} {name}: vectors without an index offset are not supported"));
    }
    match class {
        "Cif" | "TSingleImageCif" => {
            let pose = list(json, "pose")?
                .iter()
                .map(|p| match p.as_array().map(|a| a.iter().map(Json::as_f64).collect::<Vec<_>>()).as_deref() {
                    Some([Some(x), Some(y), Some(v)]) => Ok([*x as f32, *y as f32, *v as f32]),
                    _ => Err("a pose entry is not [x, y, v]".to_owned()),
                })
                .collect::<std::result::Result<Vec<_>, _>>()?;
            if pose.len() != n {
                return Err(format!("pose has {} entries for {n} keypoints", pose.len()));
            }
            let score_weights = match &json["score_weights"] {
                Json::Null => (0..n).map(|i| if i < 3 { 3.0 } else { 1.0 }).collect(),
                _ => floats(json, "score_weights", n)?,
            };
            let draw_skeleton = match &json["draw_skeleton"] {
                Json::Null => Vec::new(),
                _ => skeleton(json, "draw_skeleton", n)?,
            };
            Ok(HeadMeta::Cif(CifMeta { name, dataset, keypoints, sigmas, pose, draw_skeleton, score_weights, strides }))
        }
        "Caf" | "TSingleImageCaf" => {
            let skeleton = skeleton(json, "skeleton", n)?;
            Ok(HeadMeta::Caf(CafMeta { name, dataset, keypoints, sigmas, skeleton, strides }))
        }
        "Tcaf" => Ok(HeadMeta::Tcaf(TcafMeta { name, dataset, keypoints, sigmas, strides })),
        other => Err(format!("head class {other} is not supported")),
    }
}

fn string(json: &Json, key: &str) -> std::result::Result<String, String> {
    json[key].as_str().map(str::to_owned).ok_or(format!("{key} is not a string"))
}

fn list<'a>(json: &'a Json, key: &str) -> std::result::Result<&'a [Json], String> {
    json[key].as_array().map(Vec::as_slice).ok_or(format!("{key} is not a list"))
}

fn floats(json: &Json, key: &str, n: usize) -> std::result::Result<Vec<f32>, String> {
    let values: Vec<f32> = list(json, key)?
        .iter()
        .map(|v| v.as_f64().filter(|v| v.is_finite()).map(|v| v as f32).ok_or(format!("{key} holds a non-number")))
        .collect::<std::result::Result<_, _>>()?;
    if values.len() != n {
        return Err(format!("{key} has {} values for {n} keypoints", values.len()));
    }
    Ok(values)
}

/// A 1-based skeleton as 0-based connections, every index checked against `n` keypoints.
fn skeleton(json: &Json, key: &str, n: usize) -> std::result::Result<Vec<Connection>, String> {
    list(json, key)?
        .iter()
        .map(|pair| {
            let index = |v: Option<&Json>| {
                v.and_then(Json::as_u64).and_then(|i| usize::try_from(i).ok()).filter(|&i| (1..=n).contains(&i))
            };
            match pair.as_array().map(Vec::as_slice) {
                Some([a, b]) => match (index(Some(a)), index(Some(b))) {
                    (Some(a), Some(b)) => Ok((a - 1, b - 1)),
                    _ => Err(format!("{key}: {pair} is not a pair of keypoint numbers 1..={n}")),
                },
                _ => Err(format!("{key}: {pair} is not a pair")),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::headmeta::{PoseHeads, TrackingHeads};
    use crate::metadata::Dataset;

    #[test]
    fn untyped_metas_read_back_as_they_were() {
        for dataset in [Dataset::COCOKP, Dataset::CROWDPOSE, Dataset::APOLLOCAR_24] {
            let heads = PoseHeads::new(dataset, Strides::new(16, 2).unwrap(), false).unwrap();
            let metas = [HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)];
            let json: Vec<Json> = metas.iter().map(untyped).collect();
            assert_eq!(typed(&json, None, Path::new("x")).unwrap(), metas);
        }
        let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(16, 2).unwrap());
        let metas = [HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf), HeadMeta::Tcaf(heads.tcaf)];
        let json: Vec<Json> = metas.iter().map(untyped).collect();
        assert_eq!(typed(&json, None, Path::new("x")).unwrap(), metas);
    }
}
