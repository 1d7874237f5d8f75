//! Writes the default workpiece as binary STL (in mm) and prints its size, area and mass
//! properties: `cargo run --release --example workpiece -- [out.stl] [triangles]`.

use scanservo::scanner::{Mesh, WorkpieceParams};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let out = args.next().unwrap_or_else(|| "workpiece.stl".into());
    let triangles = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(100_000);
    let mesh = Mesh::workpiece_with(&WorkpieceParams {
        triangles,
        ..Default::default()
    })?;
    let (lo, hi) = mesh.bounding_box();
    let size = (hi - lo) * 1e3;
    let props = mesh.mass_properties(1.0)?;
    println!("triangles      {}", mesh.triangles().len());
    println!(
        "size           {:.1} x {:.1} x {:.1} mm",
        size.x, size.y, size.z
    );
    println!("surface        {:.4} m²", mesh.surface_area());
    println!("volume         {:.3} l", props.volume * 1e3);
    println!(
        "centre of mass {:.1?} mm",
        (props.com.coords * 1e3).as_slice()
    );
    println!("closed         {}", mesh.is_closed());
    if let Some(dir) = std::path::Path::new(&out).parent() {
        std::fs::create_dir_all(dir)?;
    }
    mesh.save_stl(&out, 1e3)?;
    println!("written        {out} (mm)");
    Ok(())
}
