//! OBJ (and MTL) loading, polygons kept.
//!
//! The OBJ text is parsed here, one line at a time from a buffered reader, so a file of
//! millions of faces never sits in memory whole and every error names its line. Positions
//! are parsed in f64 and recentred before the conversion to f32. Vertex numbering is the
//! file's, so groups that share vertices stay joined; vertices no face uses are dropped.
//! MTL files are read with tobj.

use std::io::BufRead;
use std::path::Path;

use glam::DVec3;

use super::{MeshMaterial, PolyMesh};
use crate::error::{Error, Result};
use crate::render::scene::read_capped;

/// The largest OBJ file read: about 2.5 GB of mesh in memory, far beyond what renders in
/// useful time. Checked before reading, so a huge file fails at once.
pub const MAX_OBJ_BYTES: u64 = 4 << 30;

/// The largest MTL file read: material libraries are a few KB; checked before reading.
pub const MAX_MTL_BYTES: u64 = 16 << 20;

/// Progress is reported after every this many bytes read.
const PROGRESS_STEP: u64 = 4 << 20;

/// Load an OBJ file, its MTL materials, and check it.
pub fn load(path: &Path) -> Result<PolyMesh> {
    load_with_progress(path, &mut |_, _| {})
}

/// [`load`], calling `progress(bytes_read, file_bytes)` as the file is read.
pub fn load_with_progress(path: &Path, progress: &mut dyn FnMut(u64, u64)) -> Result<PolyMesh> {
    let shown = path.display().to_string();
    let cannot_read = |e: std::io::Error| Error::new(format!("{shown}: cannot read: {e}"));
    let file = std::fs::File::open(path).map_err(cannot_read)?;
    let bytes = file.metadata().map_err(cannot_read)?.len();
    if bytes > MAX_OBJ_BYTES {
        return Err(Error::new(format!(
            "{shown}: {bytes} bytes, more than the {MAX_OBJ_BYTES} an OBJ file may have"
        )));
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| shown.clone());
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut mtl = |lib: &str| {
        let bytes = read_capped(&dir.join(lib), MAX_MTL_BYTES).map_err(|e| e.0)?;
        read_mtl(&bytes[..]).map_err(|e| format!("{lib}: {e}"))
    };
    let reader = std::io::BufReader::with_capacity(1 << 16, file);
    let mut report = |done: u64| progress(done, bytes);
    read(reader, &name, &shown, &mut mtl, &mut report)
}

/// The materials of MTL text.
pub fn read_mtl(mut reader: impl BufRead) -> std::result::Result<Vec<MeshMaterial>, String> {
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {e}"))?;
    check_colours(&bytes)?;
    let (materials, _) = tobj::load_mtl_buf(&mut &bytes[..]).map_err(|e| e.to_string())?;
    Ok(materials.iter().map(convert_material).collect())
}

/// tobj 4.0.5 panics (an `unwrap` in `parse_float3`) on a colour line with fewer than
/// three numbers, such as `Kd 0.5 0.5`: refuse those lines first, naming them. Found by the
/// `obj` fuzz target.
fn check_colours(mtl: &[u8]) -> std::result::Result<(), String> {
    for (i, line) in String::from_utf8_lossy(mtl).lines().enumerate() {
        let mut words = line.split_whitespace();
        if let Some(key @ ("Ka" | "Kd" | "Ks" | "Ke")) = words.next() {
            if words.take(3).count() < 3 {
                return Err(format!("line {}: `{key}` needs three numbers", i + 1));
            }
        }
    }
    Ok(())
}

/// Parse OBJ text from `reader` into a checked mesh named `name`; errors start with
/// `shown` (the path) and the line. `mtl(lib)` reads the materials an `mtllib` names
/// (a failure is a warning on the mesh); `progress(bytes)` is called every few MB.
pub fn read(
    mut reader: impl BufRead,
    name: &str,
    shown: &str,
    mtl: &mut dyn FnMut(&str) -> std::result::Result<Vec<MeshMaterial>, String>,
    progress: &mut dyn FnMut(u64),
) -> Result<PolyMesh> {
    let mut obj = Builder::default();
    let mut buf = Vec::new();
    let (mut line, mut done, mut reported) = (0usize, 0u64, 0u64);
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| Error::new(format!("{shown}: cannot read: {e}")))?;
        if n == 0 {
            break;
        }
        line += 1;
        done += n as u64;
        if done - reported >= PROGRESS_STEP {
            progress(done);
            reported = done;
        }
        if buf.contains(&0) {
            return Err(Error::new(format!(
                "{shown}: not an OBJ file (binary data)"
            )));
        }
        let text = std::str::from_utf8(&buf).map_err(|e| {
            Error::new(format!(
                "{shown}: not an OBJ file (not UTF-8 text at line {line}: {e})"
            ))
        })?;
        obj.statement(text, mtl)
            .map_err(|what| Error::new(format!("{shown}:{line}: {what}")))?;
    }
    if done != reported {
        progress(done);
    }
    obj.finish(name, shown)
}

/// The mesh as the statements so far describe it.
#[derive(Default)]
struct Builder {
    world: Vec<DVec3>,
    face_starts: Vec<u32>,
    indices: Vec<u32>,
    /// Per face, an index into `usemtl_names`; empty while every face uses the first.
    face_usemtl: Vec<u32>,
    usemtl_names: Vec<String>,
    current: u32,
    materials: Vec<MeshMaterial>,
    warnings: Vec<String>,
}

impl Builder {
    fn statement(
        &mut self,
        text: &str,
        mtl: &mut dyn FnMut(&str) -> std::result::Result<Vec<MeshMaterial>, String>,
    ) -> std::result::Result<(), String> {
        let content = text.split('#').next().unwrap_or("").trim();
        let mut words = content.split_whitespace();
        match words.next() {
            Some("v") => self.vertex(words),
            Some("f") => self.face(words),
            Some("usemtl") => {
                let name = content["usemtl".len()..].trim();
                self.current = match self.usemtl_names.iter().position(|n| n == name) {
                    Some(i) => i as u32,
                    None => {
                        self.usemtl_names.push(name.to_string());
                        self.usemtl_names.len() as u32 - 1
                    }
                };
                Ok(())
            }
            Some("mtllib") => {
                for lib in words {
                    match mtl(lib) {
                        Ok(ms) => self.materials.extend(ms),
                        Err(e) => self.warnings.push(format!("materials not loaded: {e}")),
                    }
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    fn vertex<'a>(
        &mut self,
        words: impl Iterator<Item = &'a str>,
    ) -> std::result::Result<(), String> {
        let mut p = [0.0f64; 3];
        let mut found = 0;
        for (k, c) in words.take(3).enumerate() {
            let x: f64 = c
                .parse()
                .map_err(|_| format!("vertex coordinate '{c}' is not a number"))?;
            if !x.is_finite() {
                return Err(format!("vertex coordinate '{c}' is not finite"));
            }
            p[k] = x;
            found += 1;
        }
        if found < 3 {
            return Err(format!("vertex needs 3 coordinates, found {found}"));
        }
        if self.world.len() >= u32::MAX as usize {
            return Err("more vertices than 32-bit indices can number".to_string());
        }
        self.world.push(DVec3::from_array(p));
        Ok(())
    }

    fn face<'a>(
        &mut self,
        words: impl Iterator<Item = &'a str>,
    ) -> std::result::Result<(), String> {
        let vertices = self.world.len() as i64;
        let start = self.indices.len();
        for c in words {
            let index = c.split('/').next().unwrap_or("");
            let i: i64 = index
                .parse()
                .map_err(|_| format!("face index '{c}' is not a number"))?;
            if i == 0 {
                return Err("face index 0 (OBJ indices start at 1)".to_string());
            }
            if i > vertices || -i > vertices {
                self.indices.truncate(start);
                return Err(format!(
                    "face index {i} is out of range ({vertices} vertices so far)"
                ));
            }
            self.indices
                .push(if i > 0 { i - 1 } else { vertices + i } as u32);
        }
        let corners = self.indices.len() - start;
        if corners < 3 {
            return Err(format!("face has {corners} vertices (at least 3 needed)"));
        }
        if self.indices.len() > u32::MAX as usize {
            return Err("more face corners than 32-bit indices can number".to_string());
        }
        if self.face_starts.is_empty() {
            self.face_starts.push(0);
        }
        self.face_starts.push(self.indices.len() as u32);
        if self.current != 0 && self.face_usemtl.is_empty() {
            self.face_usemtl.resize(self.face_starts.len() - 2, 0);
        }
        if !self.face_usemtl.is_empty() {
            self.face_usemtl.push(self.current);
        }
        Ok(())
    }

    fn finish(mut self, name: &str, shown: &str) -> Result<PolyMesh> {
        if self.face_starts.len() < 2 {
            return Err(Error::new(format!("{shown}: no faces")));
        }
        // Drop vertices no face uses, keeping the file's order.
        let mut remap = vec![u32::MAX; self.world.len()];
        for &i in &self.indices {
            remap[i as usize] = 0;
        }
        let mut kept = 0u32;
        for (v, r) in remap.iter_mut().enumerate() {
            if *r == 0 {
                *r = kept;
                self.world[kept as usize] = self.world[v];
                kept += 1;
            }
        }
        self.world.truncate(kept as usize);
        self.world.shrink_to_fit();
        for i in &mut self.indices {
            *i = remap[*i as usize];
        }
        drop(remap);
        self.indices.shrink_to_fit();
        self.face_starts.shrink_to_fit();
        // usemtl names to material indices; an unknown name takes the first material.
        let ids: Vec<u32> = self
            .usemtl_names
            .iter()
            .map(|n| {
                self.materials
                    .iter()
                    .position(|m| &m.name == n)
                    .unwrap_or(0) as u32
            })
            .collect();
        let mut face_materials = self.face_usemtl;
        for m in &mut face_materials {
            *m = ids[*m as usize];
        }
        face_materials.shrink_to_fit();
        let mut mesh =
            PolyMesh::from_world_positions(name, &self.world, self.face_starts, self.indices);
        drop(self.world);
        mesh.face_materials = face_materials;
        mesh.materials = self.materials;
        mesh.warnings = self
            .warnings
            .into_iter()
            .map(|w| format!("{shown}: {w}"))
            .collect();
        mesh.check()
            .map_err(|e| Error::new(format!("{shown}: {e}")))?;
        Ok(mesh)
    }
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

    fn parse(text: &str) -> Result<PolyMesh> {
        read(
            text.as_bytes(),
            "t",
            "t.obj",
            &mut |_| Ok(Vec::new()),
            &mut |_| {},
        )
    }

    #[test]
    fn errors_name_the_line() {
        let e = |text: &str| parse(text).unwrap_err().0;
        assert!(e("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n").starts_with("t.obj:3: "));
        let range = e("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
        assert!(
            range.starts_with("t.obj:4: ") && range.contains("out of range"),
            "{range}"
        );
        assert!(e("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n").contains("index 0"));
        assert!(e("v 0 0 0\nv 1 0\n").starts_with("t.obj:2: vertex needs 3"));
        assert!(e("v 0 0 0\nv 1 0 0\nf 1 2\n").starts_with("t.obj:3: face has 2"));
        assert_eq!(e("v 0 0 0\n"), "t.obj: no faces");
        assert!(e("v 0 0 0\n\0\n").contains("binary data"));
    }

    /// Relative indices, texture and normal indices, unused vertices, and materials by
    /// name whatever the order of `usemtl` and `mtllib`.
    #[test]
    fn reads_what_obj_files_hold() {
        let text = "usemtl red\nv 9 9 9\nv 0 0 0\nv 1 0 0 1\nv 0 1 0\nvt 0 0\nvn 0 0 1\n\
                    f 2/1/1 3/1/1 4/1/1\nusemtl blue\nf -3//1 -2//1 -1//1\n\
                    mtllib a.mtl\nusemtl red\nf 2 3 4\n";
        let mut libs = Vec::new();
        let mut mtl = |lib: &str| {
            libs.push(lib.to_string());
            read_mtl("newmtl blue\nKd 0 0 1\nnewmtl red\nKd 1 0 0\n".as_bytes())
        };
        let m = read(text.as_bytes(), "t", "t.obj", &mut mtl, &mut |_| {}).unwrap();
        assert_eq!(libs, ["a.mtl"]);
        assert_eq!(m.positions.len(), 3, "the unused vertex is dropped");
        assert_eq!(m.indices, [0, 1, 2, 0, 1, 2, 0, 1, 2]);
        assert_eq!(m.face_materials, [1, 0, 1]);
        assert_eq!(m.materials[1].name, "red");
        let m = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nmtllib none.mtl\n").unwrap();
        assert!(m.face_materials.is_empty() && m.warnings.is_empty());
        let mut missing = |_: &str| Err("gone".to_string());
        let m = read(
            "mtllib x.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".as_bytes(),
            "t",
            "t.obj",
            &mut missing,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(m.warnings, ["t.obj: materials not loaded: gone"]);
    }

    #[test]
    fn progress_is_reported_while_reading() {
        let mut text = String::from("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
        while text.len() < 3 * PROGRESS_STEP as usize {
            text.push_str("f 1 2 3\n");
        }
        let mut seen = Vec::new();
        let m = read(
            text.as_bytes(),
            "t",
            "t.obj",
            &mut |_| Ok(Vec::new()),
            &mut |b| seen.push(b),
        )
        .unwrap();
        assert_eq!(m.face_count(), (text.len() - 24) / 8);
        assert!(seen.len() >= 3, "{seen:?}");
        assert!(seen.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(seen.last(), Some(&(text.len() as u64)));
    }

    /// A file too large to load fails before any of it is read (a sparse file here).
    #[test]
    fn huge_files_fail_before_reading() {
        let path = std::env::temp_dir().join(format!("lagrt-huge-{}.obj", std::process::id()));
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(MAX_OBJ_BYTES + 1).unwrap();
        let e = load(&path).unwrap_err().0;
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("bytes, more than"), "{e}");
        // A huge MTL file is not read either: the mesh loads with a warning naming it.
        let dir = std::env::temp_dir().join(format!("lagrt-huge-mtl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("m.obj"),
            "mtllib big.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        )
        .unwrap();
        let f = std::fs::File::create(dir.join("big.mtl")).unwrap();
        f.set_len(MAX_MTL_BYTES + 1).unwrap();
        let m = load(&dir.join("m.obj"));
        std::fs::remove_dir_all(&dir).unwrap();
        let w = &m.unwrap().warnings;
        assert!(
            w.len() == 1 && w[0].contains("big.mtl") && w[0].contains("bytes, more than"),
            "{w:?}"
        );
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

    /// The `obj` fuzz target's first crash: a colour with two numbers panicked inside tobj.
    #[test]
    fn a_short_colour_line_is_an_error_not_a_panic() {
        let e = read_mtl("newmtl shiny\nKd 0.5 0.5\nNs 40\n".as_bytes()).unwrap_err();
        assert!(e.contains("line 2") && e.contains("Kd"), "{e}");
        assert!(read_mtl("newmtl ok\nKd 0.5 0.5 0.5\n".as_bytes()).is_ok());
    }
}
