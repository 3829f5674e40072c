//! OBJ (and MTL) loading with tobj, polygons kept.
//!
//! tobj gives no line numbers, so a light scan of the text first checks what tobj would
//! accept silently or reject vaguely (non-finite coordinates, indices of zero or out of
//! range, faces of fewer than three vertices) and names the line. Positions are parsed in
//! f64 and recentred before the conversion to f32.

use std::collections::HashMap;
use std::path::Path;

use glam::DVec3;

use super::{MeshMaterial, PolyMesh};
use crate::error::{Error, Result};

/// Load an OBJ file, its MTL materials, and check it.
pub fn load(path: &Path) -> Result<PolyMesh> {
    let shown = path.display();
    let bytes =
        std::fs::read(path).map_err(|e| Error::new(format!("{shown}: cannot read: {e}")))?;
    if bytes.iter().take(8192).any(|&b| b == 0) {
        return Err(Error::new(format!(
            "{shown}: not an OBJ file (binary data)"
        )));
    }
    let text = std::str::from_utf8(&bytes)
        .map_err(|e| Error::new(format!("{shown}: not an OBJ file (not UTF-8 text: {e})")))?;
    scan(text).map_err(|(line, what)| match line {
        0 => Error::new(format!("{shown}: {what}")),
        _ => Error::new(format!("{shown}:{line}: {what}")),
    })?;

    let options = tobj::LoadOptions {
        triangulate: false,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let (models, materials) = tobj::load_obj_buf(&mut text.as_bytes(), &options, |mtl| {
        tobj::load_mtl(dir.join(mtl))
    })
    .map_err(|e| Error::new(format!("{shown}: {e}")))?;
    let mut warnings = Vec::new();
    let materials: Vec<MeshMaterial> = match materials {
        Ok(ms) => ms.iter().map(convert_material).collect(),
        Err(e) => {
            if text.lines().any(|l| l.trim_start().starts_with("mtllib")) {
                warnings.push(format!("{shown}: materials not loaded: {e}"));
            }
            Vec::new()
        }
    };

    // tobj numbers vertices per model; vertices with bit-identical positions in different
    // models were one vertex of the file, so they are joined again (a seam between groups
    // would otherwise split smooth normals and subdivision).
    let mut world: Vec<DVec3> = Vec::new();
    let mut seen: HashMap<[u64; 3], u32> = HashMap::new();
    let mut face_starts = vec![0u32];
    let mut indices = Vec::new();
    let mut face_materials = Vec::new();
    for model in &models {
        let m = &model.mesh;
        let mut local = Vec::with_capacity(m.positions.len() / 3);
        let mut added = Vec::new();
        for p in m.positions.chunks_exact(3) {
            let key = [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()];
            let id = match seen.get(&key) {
                Some(&id) => id,
                None => {
                    world.push(DVec3::new(p[0], p[1], p[2]));
                    added.push((key, world.len() as u32 - 1));
                    world.len() as u32 - 1
                }
            };
            local.push(id);
        }
        seen.extend(added);
        let arities: Vec<u32> = if m.face_arities.is_empty() {
            vec![3; m.indices.len() / 3]
        } else {
            m.face_arities.clone()
        };
        let mut at = 0usize;
        for n in arities {
            for &i in &m.indices[at..at + n as usize] {
                indices.push(local[i as usize]);
            }
            at += n as usize;
            face_starts.push(indices.len() as u32);
            face_materials.push(m.material_id.unwrap_or(0) as u32);
        }
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| shown.to_string());
    let mut mesh = PolyMesh::from_world_positions(name, &world, face_starts, indices);
    mesh.face_materials = face_materials;
    mesh.materials = materials;
    mesh.warnings = warnings;
    if mesh.face_count() == 0 {
        return Err(Error::new(format!("{shown}: no faces")));
    }
    mesh.check()
        .map_err(|e| Error::new(format!("{shown}: {e}")))?;
    Ok(mesh)
}

fn convert_material(m: &tobj::Material) -> MeshMaterial {
    let v = |c: Option<[f64; 3]>| c.map(|c| glam::Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32));
    MeshMaterial {
        name: m.name.clone(),
        ka: v(m.ambient),
        kd: v(m.diffuse),
        ks: v(m.specular),
        ns: m.shininess.map(|n| n as f32),
        illum: m.illumination_model,
    }
}

/// Check vertex and face statements line by line; the error names the 1-based line.
fn scan(text: &str) -> std::result::Result<(), (usize, String)> {
    let mut vertices: i64 = 0;
    let mut faces = 0usize;
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut words = content.split_whitespace();
        match words.next() {
            Some("v") => {
                let coords: Vec<&str> = words.collect();
                if coords.len() < 3 {
                    return Err((
                        line,
                        format!("vertex needs 3 coordinates, found {}", coords.len()),
                    ));
                }
                for c in &coords[..3] {
                    let x: f64 = c
                        .parse()
                        .map_err(|_| (line, format!("vertex coordinate '{c}' is not a number")))?;
                    if !x.is_finite() {
                        return Err((line, format!("vertex coordinate '{c}' is not finite")));
                    }
                }
                vertices += 1;
            }
            Some("f") => {
                let corners: Vec<&str> = words.collect();
                if corners.len() < 3 {
                    return Err((
                        line,
                        format!("face has {} vertices (at least 3 needed)", corners.len()),
                    ));
                }
                for c in corners {
                    let index = c.split('/').next().unwrap_or("");
                    let i: i64 = index
                        .parse()
                        .map_err(|_| (line, format!("face index '{c}' is not a number")))?;
                    if i == 0 {
                        return Err((line, "face index 0 (OBJ indices start at 1)".to_string()));
                    }
                    if i > vertices || -i > vertices {
                        return Err((
                            line,
                            format!("face index {i} is out of range ({vertices} vertices so far)"),
                        ));
                    }
                }
                faces += 1;
            }
            _ => {}
        }
    }
    if faces == 0 {
        return Err((0, "no faces".to_string()));
    }
    Ok(())
}

/// Write `mesh` as OBJ: world positions (origin + local, printed with the shortest digits
/// that read back to the same f64), polygons kept as they are so the output can be compared
/// vertex by vertex with other tools, `usemtl` where the material changes. Written to a
/// temporary file beside `path` and renamed into place, so a failed write never leaves a
/// truncated file under the final name.
pub fn write(mesh: &PolyMesh, path: &Path) -> Result<()> {
    use std::io::Write;
    let shown = path.display();
    let fail = |e: std::io::Error| Error::new(format!("{shown}: cannot write: {e}"));
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let written = (|| -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(out, "# {} (written by lagrt)", mesh.name)?;
        writeln!(
            out,
            "# {} vertices, {} faces",
            mesh.positions.len(),
            mesh.face_count()
        )?;
        for p in &mesh.positions {
            let w = mesh.origin + p.as_dvec3();
            writeln!(out, "v {} {} {}", w.x, w.y, w.z)?;
        }
        let mut material = None;
        for (f, face) in mesh.faces().enumerate() {
            let m = mesh.face_material(f);
            if material != Some(m) {
                if let Some(mat) = mesh.materials.get(m as usize) {
                    writeln!(out, "usemtl {}", mat.name)?;
                }
                material = Some(m);
            }
            out.write_all(b"f")?;
            for &v in face {
                write!(out, " {}", v + 1)?;
            }
            out.write_all(b"\n")?;
        }
        out.into_inner().map_err(|e| e.into_error())?.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail(e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_names_the_line() {
        assert_eq!(
            scan("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
                .unwrap_err()
                .0,
            3
        );
        let e = scan("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n").unwrap_err();
        assert_eq!(e.0, 4);
        assert!(e.1.contains("out of range"));
        assert!(scan("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
            .unwrap_err()
            .1
            .contains("index 0"));
        assert!(scan("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -3\n").is_ok());
        assert!(scan("v 0 0 0\n").unwrap_err().1.contains("no faces"));
    }

    #[test]
    fn write_round_trips_polygons_and_world_positions() {
        let mut m = crate::mesh::primitives::cylinder(5);
        m.origin = DVec3::new(1e6, -2.5, 0.125);
        let dir = std::env::temp_dir().join(format!("lagrt-obj-write-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cyl.obj");
        write(&m, &path).unwrap();
        let back = load(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        // tobj renumbers vertices in order of use, so compare faces corner by corner.
        assert_eq!(back.face_starts, m.face_starts);
        assert_eq!(back.positions.len(), m.positions.len());
        for (&a, &b) in back.indices.iter().zip(&m.indices) {
            let wa = back.origin + back.positions[a as usize].as_dvec3();
            let wb = m.origin + m.positions[b as usize].as_dvec3();
            assert!((wa - wb).abs().max_element() < 1e-6, "{wa} vs {wb}");
        }
    }
}
