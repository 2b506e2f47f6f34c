//! Proves that cable-core builds and links without std and without an allocator: the
//! exported functions run the whole pipeline (count model, shape, transform, chain, fit)
//! in f32 and f64, as firmware would.
#![no_std]

use core::panic::PanicInfo;

use cable_core::{
    CalibratedSection, CountDomain, CountModel, PlanarModel, Poly27, Poly27Fit, Robot, Section,
    THESIS_SECTION_OFFSET_RAD,
};

// Without the calibration families an 8-section f32 robot stays microcontroller-sized
// (7.0 KB, 2.5 KB of it the folded tip polynomials of `Robot::tip`); with them every
// CountModel carries a 52-feature BasisModel (59 KB).
#[cfg(not(feature = "families"))]
const _: () = assert!(core::mem::size_of::<Robot<f32>>() <= 8 * 1024);
#[cfg(feature = "families")]
const _: () = assert!(core::mem::size_of::<Robot<f32>>() <= 64 * 1024);

#[panic_handler]
fn panic(_info: &PanicInfo) -> ! {
    loop {}
}

/// Tip of a two-section planar-model robot in f32 (microcontroller style); writes x, y,
/// z and returns 0, or returns 1 on a model error.
#[no_mangle]
pub extern "C" fn cable_tip_f32(counts: *const f32, out: *mut f32) -> i32 {
    if counts.is_null() || out.is_null() {
        return 1;
    }
    // SAFETY: the caller passes 6 readable and 3 writable floats.
    let (c, o) = unsafe { (core::slice::from_raw_parts(counts, 6), core::slice::from_raw_parts_mut(out, 3)) };
    let sections = [
        CalibratedSection { section: Section::thesis_middle(), model: CountModel::Planar(PlanarModel::thesis_middle()) },
        CalibratedSection { section: Section::thesis_distal(), model: CountModel::Planar(PlanarModel::thesis_distal()) },
    ];
    let Ok(robot) = Robot::new(&sections, THESIS_SECTION_OFFSET_RAD as f32) else { return 1 };
    match robot.tip(c) {
        Ok(t) => {
            o.copy_from_slice(t.as_slice());
            0
        }
        Err(_) => 1,
    }
}

/// Fits a 27-term model in f64 on the stack and evaluates it with a Poly27 robot; returns
/// the rank.
#[no_mangle]
pub extern "C" fn cable_fit_rank_f64() -> i32 {
    let mut counts = [[0.0f64; 3]; 40];
    let mut targets = [[0.0f64; 4]; 40];
    for (i, (c, t)) in counts.iter_mut().zip(targets.iter_mut()).enumerate() {
        let x = i as f64;
        *c = [x % 7.0, (x * 3.0) % 11.0, (x * 5.0) % 13.0];
        *t = [-1e-4 * c[0], -1e-5 * c[1], -1e-5 * c[2], 1e-7 * c[0] * c[1]];
    }
    let Ok(fit) = Poly27Fit::fit(&counts, &targets) else { return -1 };
    let model = Poly27 { coefficients: fit.model.coefficients, domain: CountDomain::unbounded() };
    let sec = CalibratedSection { section: Section::thesis_distal(), model: CountModel::Poly27(model) };
    let Ok(robot) = Robot::new(&[sec], 0.0) else { return -1 };
    if robot.tip(&[1.0, 2.0, 3.0]).is_err() {
        return -1;
    }
    fit.rank as i32
}

/// A kernel-family section (`cable_core::family`) in f32: tip and its 3x3 covariance
/// through `Robot::tip_with_covariance`; writes 3 + 9 floats, returns 0 (1 on error).
#[cfg(feature = "families")]
#[no_mangle]
pub extern "C" fn cable_basis_tip_cov_f32(counts: *const f32, out: *mut f32) -> i32 {
    use cable_core::family::{
        packed_index, Basis, BasisModel, InputMap, KernelBasis, Output, Warp, MAX_CENTRES, MAX_TERMS, OUTPUTS,
        PACKED_LEN,
    };
    if counts.is_null() || out.is_null() {
        return 1;
    }
    // SAFETY: the caller passes 3 readable and 12 writable floats.
    let (c, o) = unsafe { (core::slice::from_raw_parts(counts, 3), core::slice::from_raw_parts_mut(out, 12)) };
    let mut centres = [[0.0f32; 3]; MAX_CENTRES];
    for (i, ctr) in centres.iter_mut().enumerate().take(8) {
        *ctr = [i as f32 / 8.0, 0.5, 1.0 - i as f32 / 8.0];
    }
    let mut weights = [[0.0f32; OUTPUTS]; MAX_TERMS];
    weights[1] = [-2e-3, 1e-3, 1e-3, 0.0];
    weights[2] = [1e-3, -2e-3, 1e-3, 0.0];
    weights[3] = [1e-3, 1e-3, -2e-3, 0.0];
    weights[5] = [-1e-4, 0.0, 1e-4, 0.0];
    let mut factor = [0.0f32; PACKED_LEN];
    for i in 0..12 {
        factor[packed_index(i, i)] = 10.0;
    }
    let model = BasisModel {
        input: InputMap { warp: Warp::Sqrt, scale: [7.0; 3] },
        basis: Basis::Kernel(KernelBasis {
            centres,
            len: 8,
            length_scales: [0.3; 3],
            signal_variance: 2.0,
            max_training_distance: 1.0,
        }),
        output: Output::Observed,
        weights,
        precision_factor: factor,
        noise: [[1e-8, 0.0, 0.0, 0.0], [0.0, 1e-8, 0.0, 0.0], [0.0, 0.0, 1e-8, 0.0], [0.0; 4]],
        undetermined: 0,
        compresses: true,
        domain: CountDomain::unbounded(),
        max_training_leverage: 1.0,
        clamp: true,
    };
    if model.validate().is_err() {
        return 1;
    }
    let sec = CalibratedSection { section: Section::thesis_distal(), model: CountModel::Basis(model) };
    let Ok(robot) = Robot::new(&[sec], 0.0) else { return 1 };
    match robot.tip_with_covariance(c) {
        Ok(t) => {
            o[..3].copy_from_slice(t.tip.as_slice());
            o[3..].copy_from_slice(t.covariance.as_slice());
            0
        }
        Err(_) => 1,
    }
}
