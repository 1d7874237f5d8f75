//! Mesh files: binary and ASCII STL (`stl_io`), OBJ (`tobj`), PLY (our reader, ASCII and
//! binary), and a binary STL writer.

use std::io::{BufRead, Cursor, Read};
use std::path::Path;

use nalgebra::Point3;

use crate::error::{MeshError, Result};
use crate::mesh::Mesh;

/// Mesh file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Binary or ASCII STL.
    Stl,
    /// Wavefront OBJ (polygons are triangulated).
    Obj,
    /// Stanford PLY, ASCII or binary (polygons are fan-triangulated).
    Ply,
}

impl MeshFormat {
    fn name(self) -> &'static str {
        match self {
            Self::Stl => "STL",
            Self::Obj => "OBJ",
            Self::Ply => "PLY",
        }
    }
}

impl Mesh {
    /// Loads a mesh file, choosing the format by extension, and multiplies every coordinate
    /// by `scale` (CAD files are usually in mm: pass 1e-3 for metres).
    pub fn load(path: impl AsRef<Path>, scale: f64) -> Result<Self> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        let format = match ext.as_deref() {
            Some("stl") => MeshFormat::Stl,
            Some("obj") => MeshFormat::Obj,
            Some("ply") => MeshFormat::Ply,
            _ => return Err(MeshError::UnknownFormat { path: name }),
        };
        let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
            path: name.clone(),
            source,
        })?;
        Self::from_bytes(&bytes, format, scale).map_err(|e| match e {
            MeshError::Parse {
                format, message, ..
            } => MeshError::Parse {
                path: name,
                format,
                message,
            },
            other => other,
        })
    }

    /// Parses a mesh from bytes in the given format, scaled by `scale`.
    pub fn from_bytes(bytes: &[u8], format: MeshFormat, scale: f64) -> Result<Self> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(MeshError::InvalidParameter {
                name: "scale",
                value: scale,
                reason: "must be positive and finite",
            });
        }
        let parse_err = |message: String| MeshError::Parse {
            path: "<bytes>".into(),
            format: format.name(),
            message,
        };
        let (vertices, triangles) = match format {
            MeshFormat::Stl => read_stl(bytes).map_err(parse_err)?,
            MeshFormat::Obj => read_obj(bytes).map_err(parse_err)?,
            MeshFormat::Ply => read_ply(bytes).map_err(parse_err)?,
        };
        let vertices = vertices
            .into_iter()
            .map(|p| Point3::from(p.coords * scale))
            .collect();
        Mesh::new(vertices, triangles)
    }

    /// Writes the mesh as binary STL (f32 coordinates, multiplied by `scale`).
    pub fn save_stl(&self, path: impl AsRef<Path>, scale: f64) -> Result<()> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let mut buf = Vec::with_capacity(84 + 50 * self.triangles().len());
        self.write_stl(&mut buf, scale)
            .map_err(|source| MeshError::Io {
                path: name.clone(),
                source,
            })?;
        // Write beside the target and rename, so an existing file is never left half written.
        let tmp = path.with_extension("stl.tmp");
        std::fs::write(&tmp, &buf)
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|source| MeshError::Io { path: name, source })
    }

    /// Writes the mesh as binary STL into `w`.
    pub fn write_stl(&self, w: &mut impl std::io::Write, scale: f64) -> std::io::Result<()> {
        let f = |p: &Point3<f64>| {
            stl_io::Vertex::new([
                (p.x * scale) as f32,
                (p.y * scale) as f32,
                (p.z * scale) as f32,
            ])
        };
        let tris = self
            .triangles()
            .iter()
            .zip(self.normals())
            .map(|(t, n)| stl_io::Triangle {
                normal: stl_io::Normal::new([n.x as f32, n.y as f32, n.z as f32]),
                vertices: t.map(|i| f(&self.vertices()[i as usize])),
            });
        stl_io::write_stl(w, tris)
    }
}

type Raw = (Vec<Point3<f64>>, Vec<[u32; 3]>);

fn to_u32(i: usize) -> std::result::Result<u32, String> {
    u32::try_from(i).map_err(|_| format!("index {i} does not fit 32 bits"))
}

fn read_stl(bytes: &[u8]) -> std::result::Result<Raw, String> {
    // A binary STL declares its triangle count; check it against the size before parsing so
    // a corrupt header cannot ask for a huge allocation.
    let ascii = bytes.trim_ascii_start().starts_with(b"solid") && !looks_binary(bytes);
    if !ascii {
        if bytes.len() < 84 {
            return Err(format!(
                "{} bytes is shorter than a binary STL header (84)",
                bytes.len()
            ));
        }
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if bytes.len() < 84 + 50 * n {
            return Err(format!(
                "header announces {n} triangles but the file holds {}",
                (bytes.len() - 84) / 50
            ));
        }
    }
    let mut cur = Cursor::new(bytes);
    let mesh = std::panic::catch_unwind(move || stl_io::read_stl(&mut cur))
        .map_err(|_| "malformed STL".to_string())?
        .map_err(|e| e.to_string())?;
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| Point3::new(v.0[0] as f64, v.0[1] as f64, v.0[2] as f64))
        .collect();
    let triangles = mesh
        .faces
        .iter()
        .map(|f| {
            Ok([
                to_u32(f.vertices[0])?,
                to_u32(f.vertices[1])?,
                to_u32(f.vertices[2])?,
            ])
        })
        .collect::<std::result::Result<_, String>>()?;
    Ok((vertices, triangles))
}

/// A file that starts with "solid" may still be binary (some exporters write that header):
/// it is binary when its size matches the announced triangle count.
fn looks_binary(bytes: &[u8]) -> bool {
    bytes.len() >= 84 && {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        bytes.len() == 84 + 50 * n
    }
}

fn read_obj(bytes: &[u8]) -> std::result::Result<Raw, String> {
    let mut reader = std::io::BufReader::new(bytes);
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) =
        tobj::load_obj_buf(&mut reader, &opts, |_| Err(tobj::LoadError::OpenFileFailed))
            .map_err(|e| e.to_string())?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for m in models {
        let base = vertices.len();
        for p in m.mesh.positions.chunks_exact(3) {
            vertices.push(Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        }
        for t in m.mesh.indices.chunks_exact(3) {
            triangles.push([
                to_u32(base + t[0] as usize)?,
                to_u32(base + t[1] as usize)?,
                to_u32(base + t[2] as usize)?,
            ]);
        }
    }
    Ok((vertices, triangles))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PlyFormat {
    Ascii,
    Little,
    Big,
}

#[derive(Debug, Clone, Copy)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return Err(format!("unknown property type `{s}`")),
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

#[derive(Debug)]
enum PlyProperty {
    Scalar(String, PlyType),
    List(String, PlyType, PlyType),
}

#[derive(Debug)]
struct PlyElement {
    name: String,
    count: usize,
    properties: Vec<PlyProperty>,
}

/// Reads values of a PLY body one at a time, ASCII or binary.
struct PlyValues<'a> {
    format: PlyFormat,
    bytes: &'a [u8],
    pos: usize,
    tokens: std::str::SplitAsciiWhitespace<'a>,
}

impl PlyValues<'_> {
    fn next(&mut self, t: PlyType) -> std::result::Result<f64, String> {
        if self.format == PlyFormat::Ascii {
            let tok = self.tokens.next().ok_or("unexpected end of data")?;
            return tok
                .parse::<f64>()
                .map_err(|_| format!("`{tok}` is not a number"));
        }
        let n = t.size();
        let raw = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or("unexpected end of data")?;
        self.pos += n;
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(raw);
        if self.format == PlyFormat::Big {
            b[..n].reverse();
        }
        Ok(match t {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F64 => f64::from_le_bytes(b),
        })
    }
}

/// A PLY file's header: its format, its elements with their properties, and its length
/// (bytes).
fn read_ply_header(
    bytes: &[u8],
) -> std::result::Result<(PlyFormat, Vec<PlyElement>, usize), String> {
    let mut reader = bytes;
    let mut line = String::new();
    let mut header_len = 0;
    let mut next_line =
        |line: &mut String, header_len: &mut usize| -> std::result::Result<(), String> {
            line.clear();
            let mut raw = Vec::new();
            let n = (&mut reader)
                .take(4096)
                .read_until(b'\n', &mut raw)
                .map_err(|e| e.to_string())?;
            if n == 0 {
                return Err("header ends without `end_header`".into());
            }
            *header_len += n;
            *line = String::from_utf8(raw)
                .map_err(|_| "header is not text")?
                .trim()
                .to_string();
            Ok(())
        };
    next_line(&mut line, &mut header_len)?;
    if line != "ply" {
        return Err("missing `ply` magic".into());
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    loop {
        next_line(&mut line, &mut header_len)?;
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        match words.as_slice() {
            ["format", f, _] => {
                format = Some(match *f {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::Little,
                    "binary_big_endian" => PlyFormat::Big,
                    _ => return Err(format!("unknown format `{f}`")),
                })
            }
            ["element", name, count] => elements.push(PlyElement {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| format!("bad element count `{count}`"))?,
                properties: Vec::new(),
            }),
            ["property", "list", ct, it, name] => elements
                .last_mut()
                .ok_or("property before any element")?
                .properties
                .push(PlyProperty::List(
                    name.to_string(),
                    PlyType::parse(ct)?,
                    PlyType::parse(it)?,
                )),
            ["property", t, name] => elements
                .last_mut()
                .ok_or("property before any element")?
                .properties
                .push(PlyProperty::Scalar(name.to_string(), PlyType::parse(t)?)),
            ["end_header"] => break,
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(format!("unexpected header line `{line}`")),
        }
    }
    let format = format.ok_or("missing `format` line")?;
    Ok((format, elements, header_len))
}

fn read_ply(bytes: &[u8]) -> std::result::Result<Raw, String> {
    let (format, elements, header_len) = read_ply_header(bytes)?;
    let body = &bytes[header_len..];
    let text = if format == PlyFormat::Ascii {
        std::str::from_utf8(body).map_err(|_| "ASCII body is not text")?
    } else {
        ""
    };
    let mut values = PlyValues {
        format,
        bytes: body,
        pos: 0,
        tokens: text.split_ascii_whitespace(),
    };
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for el in &elements {
        // No element can have more entries than the body has bytes: cap the reservation.
        let reserve = el.count.min(body.len());
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        if is_vertex {
            vertices.reserve(reserve);
        }
        for _ in 0..el.count {
            let mut xyz = [f64::NAN; 3];
            let mut seen = [false; 3];
            for p in &el.properties {
                match p {
                    PlyProperty::Scalar(name, t) => {
                        let v = values.next(*t)?;
                        if is_vertex && let Some(k) = ["x", "y", "z"].iter().position(|c| c == name)
                        {
                            xyz[k] = v;
                            seen[k] = true;
                        }
                    }
                    PlyProperty::List(name, ct, it) => {
                        let want = is_face && (name == "vertex_indices" || name == "vertex_index");
                        read_ply_list(&mut values, (*ct, *it), want, &mut triangles)?;
                    }
                }
            }
            if is_vertex {
                if !seen.iter().all(|s| *s) {
                    return Err("vertex element lacks x, y or z".into());
                }
                vertices.push(Point3::new(xyz[0], xyz[1], xyz[2]));
            }
        }
    }
    Ok((vertices, triangles))
}

/// One list property of a PLY element (its count and item types `ct`, `it`): read past,
/// or, if `want` (a face's vertex indices), fan-triangulated into `triangles`.
fn read_ply_list(
    values: &mut PlyValues<'_>,
    (ct, it): (PlyType, PlyType),
    want: bool,
    triangles: &mut Vec<[u32; 3]>,
) -> std::result::Result<(), String> {
    let n = values.next(ct)?;
    if !(0.0..=1e6).contains(&n) || n.fract() != 0.0 {
        return Err(format!("bad list length {n}"));
    }
    let n = n as usize;
    let mut idx = [0u32; 3];
    for k in 0..n {
        let v = values.next(it)?;
        if !want {
            continue;
        }
        if !(0.0..=u32::MAX as f64).contains(&v) || v.fract() != 0.0 {
            return Err(format!("bad vertex index {v}"));
        }
        let v = v as u32;
        // Fan triangulation: (i0, i_{k-1}, i_k).
        match k {
            0 => idx[0] = v,
            1 => idx[1] = v,
            _ => {
                idx[2] = v;
                triangles.push(idx);
                idx[1] = v;
            }
        }
    }
    Ok(())
}
