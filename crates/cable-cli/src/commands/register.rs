//! `cable-cli register`: the rigid transform from a tracker's frame to the base frame,
//! fitted to paired points (`cable_track::registration`).

use cable_track::registration;

use crate::cli::{RegisterArgs, ReportFormat};
use crate::error::CliResult;

/// Fits, prints the transform and its residual, and writes `--out`.
pub fn run(args: &RegisterArgs) -> CliResult {
    let pairs = registration::read_pairs(&args.points)?;
    let reg = registration::fit(&pairs, &args.from_frame)?;
    if let Some(out) = &args.out {
        reg.save(out)?;
    }
    match args.format.format {
        ReportFormat::Json => println!(
            "{}",
            serde_json::to_string(&reg).expect("a registration serialises")
        ),
        ReportFormat::Text => {
            println!(
                "registration `{}` -> `{}` from {} point pairs:",
                reg.from_frame, reg.to_frame, reg.points
            );
            for (i, row) in reg.rotation.iter().enumerate() {
                let t = reg.translation_m[i];
                println!(
                    "  [{:>10.6} {:>10.6} {:>10.6}]   t{} = {:>9.3} mm",
                    row[0],
                    row[1],
                    row[2],
                    ["x", "y", "z"][i],
                    t * 1e3
                );
            }
            println!(
                "RMS residual {:.3} mm (largest {:.3} mm)",
                reg.rms_residual_m * 1e3,
                reg.max_residual_m * 1e3
            );
            if let Some(out) = &args.out {
                println!("written to {}", out.display());
            }
        }
    }
    Ok(())
}
