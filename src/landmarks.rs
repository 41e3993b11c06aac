//! Landmark files (spec/LANDMARKS.md), parsed once for every command that reads them: the
//! control points in basis-column order, their names, the ES pair, the FAPU unit and the
//! paper's fixed-region vertices, with the face's FAPU measured from them. Also the plain
//! vertex-index lists (`[3, 17, …]` or `{"KEY": [...]}`) that name fixed vertices.

use crate::clone::{FapuUnit, fapu};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::path::Path;

/// A parsed landmarks file. Vertex indices are in the mesh's file order, unchecked against
/// any mesh: [`Landmarks::fapu`] and the commands check them where a mesh is known.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Landmarks {
    /// Where it came from, for errors.
    pub source: String,
    /// Control points, in the order of the basis columns.
    pub control_points: Vec<u32>,
    /// Named control points → vertex.
    pub names: HashMap<String, u32>,
    /// The `es` pair (inner eye corners), when given.
    pub es: Option<[u32; 2]>,
    /// The unit named by `fapu`, when given (the default is ES).
    pub fapu_unit: Option<FapuUnit>,
    /// The paper's fixed-region rule: nose tip and forehead vertices, when both are given.
    pub nose_forehead: Option<(u32, u32)>,
}

fn vertex(v: &serde_json::Value) -> Option<u32> {
    v.as_u64()
        .filter(|&u| u <= u32::MAX as u64)
        .map(|u| u as u32)
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .map_err(|e| Error::input(path.display().to_string(), e.to_string()))
}

fn parse_json(text: &str, source: &str) -> Result<serde_json::Value> {
    serde_json::from_str(text).map_err(|e| Error::input(source, format!("invalid JSON: {e}")))
}

/// Vertex indices of `v`: a bare array, or the array under `key`; each entry a number or an
/// object with `"vertex"`. Errors name `source` and the entry.
fn indices_in(v: &serde_json::Value, key: &str, source: &str) -> Result<Vec<u32>> {
    let arr = if v.is_array() { v } else { &v[key] };
    let arr = arr.as_array().ok_or_else(|| {
        Error::input(
            source,
            format!("expected an array or an object with \"{key}\""),
        )
    })?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| {
            let x = if x.is_object() { &x["vertex"] } else { x };
            vertex(x)
                .ok_or_else(|| Error::input(source, format!("entry {i} is not a vertex index")))
        })
        .collect()
}

/// A vertex-index list file (`[3, 17, …]`, or an object holding the list under `key`).
///
/// # Errors
/// [`Error::Input`] naming the file and the bad entry.
pub fn read_indices(path: &Path, key: &str) -> Result<Vec<u32>> {
    let source = path.display().to_string();
    indices_in(&parse_json(&read_text(path)?, &source)?, key, &source)
}

impl Landmarks {
    /// Reads and parses a landmarks file.
    ///
    /// # Errors
    /// As [`Landmarks::parse`], and [`Error::Input`] when the file cannot be read.
    pub fn read(path: &Path) -> Result<Landmarks> {
        Self::parse(&read_text(path)?, &path.display().to_string())
    }

    /// Parses landmarks JSON; `source` names it in errors.
    ///
    /// # Errors
    /// [`Error::Input`] naming `source` and the entry: not JSON, no control points, an entry
    /// that is not a vertex index, a name used twice, an `es` that is not two vertices, an
    /// unknown FAPU unit.
    pub fn parse(text: &str, source: &str) -> Result<Landmarks> {
        let j = parse_json(text, source)?;
        let control_points = indices_in(&j, "control_points", source)?;
        let mut names = HashMap::new();
        for (i, e) in j["control_points"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
        {
            if let Some(name) = e["name"].as_str() {
                // indices_in has checked every entry's vertex.
                let v = vertex(&e["vertex"]).unwrap_or_default();
                if names.insert(name.to_string(), v).is_some() {
                    return Err(Error::input(
                        source,
                        format!("entry {i}: the name '{name}' is used twice"),
                    ));
                }
            }
        }
        let es = match &j["es"] {
            serde_json::Value::Null => None,
            v => match v
                .as_array()
                .map(|a| a.iter().map(vertex).collect::<Vec<_>>())
            {
                Some(p) if p.len() == 2 && p.iter().all(Option::is_some) => {
                    Some([p[0].unwrap_or_default(), p[1].unwrap_or_default()])
                }
                _ => return Err(Error::input(source, "\"es\" must list two vertex indices")),
            },
        };
        let fapu_unit = match &j["fapu"] {
            serde_json::Value::Null => None,
            v => Some(
                v.as_str()
                    .ok_or_else(|| Error::input(source, "\"fapu\" must be a unit name"))?
                    .parse::<FapuUnit>()
                    .map_err(|e| Error::input(source, e.to_string()))?,
            ),
        };
        let nose_forehead = match (vertex(&j["nose_tip"]), vertex(&j["forehead"])) {
            (Some(n), Some(f)) => Some((n, f)),
            _ => None,
        };
        Ok(Landmarks {
            source: source.to_string(),
            control_points,
            names,
            es,
            fapu_unit,
            nose_forehead,
        })
    }

    /// The face's FAPU (spec/LANDMARKS.md) on `positions` (file vertex order): the unit named
    /// by `fapu` (default ES); ES on the `es` pair when one is given, otherwise measured
    /// between the named landmarks the unit needs. `None` when the file gives neither and
    /// names no unit.
    ///
    /// # Errors
    /// [`Error::Input`] for an `es` vertex beyond the mesh, or a named unit whose landmarks
    /// are missing.
    pub fn fapu(&self, positions: &[[f64; 3]]) -> Result<Option<f64>> {
        let unit = self.fapu_unit.unwrap_or(FapuUnit::Es);
        if let (FapuUnit::Es, Some(es)) = (unit, self.es) {
            let at = |v: u32| {
                positions.get(v as usize).copied().ok_or_else(|| {
                    Error::input(
                        &self.source,
                        format!(
                            "\"es\" entry {v} is not a vertex of the mesh ({} vertices)",
                            positions.len()
                        ),
                    )
                })
            };
            let (p, q) = (at(es[0])?, at(es[1])?);
            return Ok(Some(
                (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt(),
            ));
        }
        let point = |n: &str| {
            self.names
                .get(n)
                .and_then(|&v| positions.get(v as usize).copied())
        };
        match fapu(unit, point) {
            Ok(d) => Ok(Some(d)),
            Err(e) if self.fapu_unit.is_some() => Err(Error::input(&self.source, e.to_string())),
            Err(_) => Ok(None),
        }
    }

    /// The control points mapped through `table` (file vertex → welded vertex, say).
    ///
    /// # Errors
    /// [`Error::Input`] naming the file and the first control point beyond `table`.
    pub fn control_points_in(&self, table: &[u32]) -> Result<Vec<u32>> {
        self.control_points
            .iter()
            .map(|&v| self.map(v, table, "control point"))
            .collect()
    }

    /// Vertex `v` of this file mapped through `table`; `what` names it in the error.
    ///
    /// # Errors
    /// [`Error::Input`] when `v` is beyond `table`.
    pub fn map(&self, v: u32, table: &[u32], what: &str) -> Result<u32> {
        table.get(v as usize).copied().ok_or_else(|| {
            Error::input(
                &self.source,
                format!("{what} {v} is out of range ({} vertices)", table.len()),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_is_read_once_and_named_in_errors() {
        let l = Landmarks::parse(
            r#"{"control_points": [{"vertex": 2, "name": "3.11"}, 5, {"vertex": 7, "name": "3.12"}],
                "nose_tip": 5, "forehead": 7, "fapu": "ES"}"#,
            "face.json",
        )
        .unwrap();
        assert_eq!(l.control_points, vec![2, 5, 7]);
        assert_eq!(l.names.get("3.12"), Some(&7));
        assert_eq!(l.nose_forehead, Some((5, 7)));
        let mut pos = vec![[0.0; 3]; 8];
        pos[2] = [1.0, 0.0, 0.0];
        pos[7] = [-2.0, 0.0, 0.0];
        assert_eq!(l.fapu(&pos).unwrap(), Some(3.0));
        // A bare array is the control points alone, and gives no FAPU.
        let bare = Landmarks::parse("[4, 1]", "b.json").unwrap();
        assert_eq!(bare.control_points, vec![4, 1]);
        assert_eq!(bare.fapu(&pos).unwrap(), None);
        // The es pair wins over named corners and is checked against the mesh.
        let es = Landmarks::parse(r#"{"control_points": [0], "es": [0, 9]}"#, "es.json").unwrap();
        let e = es.fapu(&pos).unwrap_err().to_string();
        assert!(e.contains("es.json") && e.contains("9"), "{e}");
        for (bad, want) in [
            (r#"{"control_points": [1, "x"]}"#, "entry 1"),
            (
                r#"{"control_points": [{"vertex": 1, "name": "a"}, {"vertex": 2, "name": "a"}]}"#,
                "used twice",
            ),
            (r#"{"control_points": [1], "es": [1]}"#, "two vertex"),
            (r#"{"control_points": [1], "fapu": "XX"}"#, "XX"),
            (r#"{"points": [1]}"#, "control_points"),
        ] {
            let e = Landmarks::parse(bad, "bad.json").unwrap_err().to_string();
            assert!(e.contains("bad.json") && e.contains(want), "{bad}: {e}");
        }
        // A named unit whose landmarks are missing is an error, not a silent fallback.
        let mw = Landmarks::parse(r#"{"control_points": [1], "fapu": "MW"}"#, "mw.json").unwrap();
        assert!(mw.fapu(&pos).unwrap_err().to_string().contains("8.3"));
        assert!(
            l.map(9, &[0, 1], "nose_tip")
                .unwrap_err()
                .to_string()
                .contains("nose_tip 9")
        );
    }
}
