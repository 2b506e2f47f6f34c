//! One module per command. Each takes its argument struct from [`crate::cli`] and
//! returns a [`crate::error::CliResult`]; printing goes through [`crate::output`].

pub mod calibrations;
pub mod demo;
pub mod feedback;
pub mod fit;
pub mod fit_family;
pub mod fit_robot;
pub mod fit_section;
pub mod fk;
pub mod goto;
pub mod ik;
pub mod monitor;
pub mod ports;
pub mod record;
pub mod register;
pub mod reproduce;
pub mod send;
pub mod shape;
pub mod sim;
pub mod teleop;
pub mod trace;

use cable_core::Section;

use crate::cli::{SectionArgs, SectionPreset};
use crate::error::{CliError, CliResult};

/// The section described by `--section` and its overrides, with its name.
pub fn section_from(args: &SectionArgs) -> CliResult<(&'static str, Section<f64>)> {
    let (name, preset) = match args.section {
        SectionPreset::Distal => ("distal", Section::thesis_distal()),
        SectionPreset::Middle => ("middle", Section::thesis_middle()),
        SectionPreset::Base => ("base", Section::thesis_base()),
    };
    let section = Section::with_tendon_angles(
        args.length.unwrap_or(preset.length()),
        args.tendon_radius.unwrap_or(preset.tendon_radius()),
        preset.tendon_angles(),
        args.springs.unwrap_or(preset.has_springs()),
    )
    .map_err(|e| CliError::Input(format!("--length/--tendon-radius: {e}")))?;
    Ok((name, section))
}

/// A number for a person to read: 6 decimals, or 7 significant digits in scientific
/// notation when it is very small or very large; `0` for zero.
pub fn fmt_value(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 {
        "0".into()
    } else if (1e-4..1e6).contains(&a) {
        format!("{x:.6}")
    } else {
        format!("{x:.6e}")
    }
}

/// 1e3: metres to millimetres, for text reports.
pub const MM: f64 = 1e3;

/// A length in millimetres with 2 decimals, or `-` when absent.
pub fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{:.2}", v * MM))
}

/// The monomial sigma1^p1 sigma2^p2 sigma3^p3 written out (`s1^2 s2 s3`, `1` for the
/// constant term).
pub fn monomial_name(e: [u8; 3]) -> String {
    let parts: Vec<String> = e
        .iter()
        .enumerate()
        .filter(|(_, &p)| p > 0)
        .map(|(i, &p)| {
            if p == 1 {
                format!("s{}", i + 1)
            } else {
                format!("s{}^{p}", i + 1)
            }
        })
        .collect();
    if parts.is_empty() {
        "1".into()
    } else {
        parts.join(" ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_for_people() {
        assert_eq!(fmt_value(0.0), "0");
        assert_eq!(fmt_value(-0.0), "0");
        assert_eq!(fmt_value(-0.0005), "-0.000500");
        assert_eq!(fmt_value(4.40156), "4.401560");
        assert_eq!(fmt_value(-9.381384e-18), "-9.381384e-18");
        assert_eq!(fmt_value(1.1883e15), "1.188300e15");
    }

    #[test]
    fn monomials_are_named() {
        assert_eq!(monomial_name([0, 0, 0]), "1");
        assert_eq!(monomial_name([1, 1, 1]), "s1 s2 s3");
        assert_eq!(monomial_name([2, 0, 1]), "s1^2 s3");
    }

    #[test]
    fn section_overrides() {
        let args = SectionArgs {
            section: SectionPreset::Middle,
            length: Some(0.5),
            tendon_radius: None,
            springs: Some(false),
        };
        let (name, s) = section_from(&args).unwrap();
        assert_eq!(name, "middle");
        assert_eq!(s.length(), 0.5);
        assert_eq!(s.tendon_radius(), cable_core::THESIS_TENDON_RADIUS_M);
        assert!(!s.has_springs());
        let bad = SectionArgs {
            length: Some(-1.0),
            ..args
        };
        assert!(section_from(&bad).unwrap_err().to_string().contains("--length"));
    }
}
