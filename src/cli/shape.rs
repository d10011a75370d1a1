//! `knitd shape`: export a procedural garment shape as an OBJ file.

use std::path::PathBuf;

use crate::mesh::shapes::{Hemisphere, Shape, Sheet, Sleeve, TriplePeak};

/// The shapes `knitd shape` can build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ShapeName {
    Hemisphere,
    TriplePeak,
    Sleeve,
    Sheet,
}

/// Options of `knitd shape`. Parameters not given keep the shape's defaults (docs/field.md).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which shape to build.
    #[arg(value_enum)]
    pub name: ShapeName,
    /// Output OBJ file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Target edge length (mm): the mesh resolution.
    #[arg(long, allow_hyphen_values = true)]
    pub edge_mm: Option<f64>,
    /// hemisphere: radius (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub radius_mm: Option<f64>,
    /// triple-peak: side of the square (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub size_mm: Option<f64>,
    /// triple-peak: peak height (mm); sheet: height of the rectangle (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub height_mm: Option<f64>,
    /// sleeve: length (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub length_mm: Option<f64>,
    /// sleeve: radius at z = 0 (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub radius_start_mm: Option<f64>,
    /// sleeve: radius at z = length (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub radius_end_mm: Option<f64>,
    /// sheet: width (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub width_mm: Option<f64>,
}

impl Args {
    /// The shape these options describe; an option that does not belong to the shape is an
    /// error rather than silently ignored.
    pub fn shape(&self) -> miette::Result<Shape> {
        let given = [
            ("--radius-mm", self.radius_mm.is_some()),
            ("--size-mm", self.size_mm.is_some()),
            ("--height-mm", self.height_mm.is_some()),
            ("--length-mm", self.length_mm.is_some()),
            ("--radius-start-mm", self.radius_start_mm.is_some()),
            ("--radius-end-mm", self.radius_end_mm.is_some()),
            ("--width-mm", self.width_mm.is_some()),
        ];
        let allowed: &[&str] = match self.name {
            ShapeName::Hemisphere => &["--radius-mm"],
            ShapeName::TriplePeak => &["--size-mm", "--height-mm"],
            ShapeName::Sleeve => &["--length-mm", "--radius-start-mm", "--radius-end-mm"],
            ShapeName::Sheet => &["--width-mm", "--height-mm"],
        };
        if let Some((flag, _)) = given
            .iter()
            .find(|(flag, set)| *set && !allowed.contains(flag))
        {
            return Err(miette::miette!(
                help = format!("options of this shape: --edge-mm {}", allowed.join(" ")),
                "{flag} does not apply to shape `{}`",
                shape_label(self.name)
            ));
        }
        let pick = |value: Option<f64>, default: f64| value.unwrap_or(default);
        Ok(match self.name {
            ShapeName::Hemisphere => {
                let d = Hemisphere::default();
                Shape::Hemisphere(Hemisphere {
                    radius_mm: pick(self.radius_mm, d.radius_mm),
                    edge_mm: pick(self.edge_mm, d.edge_mm),
                })
            }
            ShapeName::TriplePeak => {
                let d = TriplePeak::default();
                Shape::TriplePeak(TriplePeak {
                    size_mm: pick(self.size_mm, d.size_mm),
                    height_mm: pick(self.height_mm, d.height_mm),
                    edge_mm: pick(self.edge_mm, d.edge_mm),
                })
            }
            ShapeName::Sleeve => {
                let d = Sleeve::default();
                Shape::Sleeve(Sleeve {
                    length_mm: pick(self.length_mm, d.length_mm),
                    radius_start_mm: pick(self.radius_start_mm, d.radius_start_mm),
                    radius_end_mm: pick(self.radius_end_mm, d.radius_end_mm),
                    edge_mm: pick(self.edge_mm, d.edge_mm),
                })
            }
            ShapeName::Sheet => {
                let d = Sheet::default();
                Shape::Sheet(Sheet {
                    width_mm: pick(self.width_mm, d.width_mm),
                    height_mm: pick(self.height_mm, d.height_mm),
                    edge_mm: pick(self.edge_mm, d.edge_mm),
                })
            }
        })
    }
}

fn shape_label(name: ShapeName) -> &'static str {
    match name {
        ShapeName::Hemisphere => "hemisphere",
        ShapeName::TriplePeak => "triple-peak",
        ShapeName::Sleeve => "sleeve",
        ShapeName::Sheet => "sheet",
    }
}

pub fn run(args: Args) -> miette::Result<()> {
    let shape = args.shape()?;
    let mesh = shape.build()?;
    crate::atomic::write_atomic(&args.output, crate::mesh::format_obj(&mesh).as_bytes())
        .map_err(|e| miette::miette!("cannot write {}: {e}", args.output.display()))?;
    println!(
        "{}: {} {} vertices, {} triangles, {:.1} mm²",
        args.output.display(),
        shape.name(),
        mesh.vertex_count(),
        mesh.triangle_count(),
        mesh.area()
    );
    Ok(())
}
