//! The calibration-file form of a [`BasisModel`] (a count model with a predictive
//! covariance): two model entries, `polynomial` and `kernel`, the variants
//! `ModelEntry::Polynomial` and `ModelEntry::Kernel` of [`crate::calibration::ModelEntry`]
//! (`#[serde(tag = "family")]`, newtype variants around these structs).

use serde::{Deserialize, Serialize};

use crate::calibration::{patterns_to_sets, sets_to_patterns};
use crate::family::{
    packed_index, Basis, BasisModel, InputMap, KernelBasis, MonomialBasis, Output, Warp, KERNEL_TREND_TERMS,
    MAX_CENTRES, MAX_TERMS, OUTPUTS, PACKED_LEN,
};
use cable_core::{CountDomain, Section};

/// What a model's outputs are ([`Output`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputEntry {
    /// The observed length changes l1, l2, l3 (m).
    Observed,
    /// (s - L0 (m), phi (rad), sqrt(phi) cos theta, sqrt(phi) sin theta (sqrt(rad))); the
    /// layout map comes from the section's geometry.
    Polar,
}

/// The warp of the input map, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarpEntry {
    /// z = sigma.
    Identity,
    /// z = sign(sigma) (sqrt(|sigma| + 1) - 1).
    Sqrt,
}

impl From<Warp> for WarpEntry {
    fn from(w: Warp) -> Self {
        match w {
            Warp::Identity => WarpEntry::Identity,
            Warp::Sqrt => WarpEntry::Sqrt,
        }
    }
}

impl From<WarpEntry> for Warp {
    fn from(w: WarpEntry) -> Self {
        match w {
            WarpEntry::Identity => Warp::Identity,
            WarpEntry::Sqrt => Warp::Sqrt,
        }
    }
}

/// How a family's model was fitted and how well it predicts held-out rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilySummary {
    /// The data the model was fitted on.
    pub data: String,
    /// Rows fitted.
    pub rows: usize,
    /// Numerical rank (determined features).
    pub rank: usize,
    /// Condition number of the scaled (penalised) system.
    pub condition_number: f64,
    /// Effective number of parameters (sum of leverages).
    pub effective_parameters: f64,
    /// Ridge penalty, when the family has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub penalty: Option<f64>,
    /// Training RMS tip error (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_rms_m: Option<f64>,
    /// Leave-one-out RMS tip error (m), every fold refitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_cv_rms_m: Option<f64>,
    /// Leave-one-out median tip error (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_cv_median_m: Option<f64>,
    /// Repeated 5-fold RMS tip error: mean and standard deviation over seeds (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_kfold_rms_m: Option<[f64; 2]>,
}

/// Fields shared by both entries (not serialised itself: the entries spell them out, so
/// that `deny_unknown_fields` works).
#[derive(Debug, Clone, PartialEq)]
struct CommonEntry {
    /// The family that produced the model (`thesis27`, `poly3`, `ridge27`, `kernel`, ...).
    pub name: String,
    /// Warp of the counts.
    pub warp: WarpEntry,
    /// Per-channel divisor after the warp (> 0).
    pub input_scale: [f64; 3],
    /// What the outputs are.
    pub output: OutputEntry,
    /// Per feature, the weights of the outputs (3 observed length changes in m, or the 4
    /// polar outputs).
    pub weights: Vec<Vec<f64>>,
    /// Rows of the lower-triangular factor L of the posterior precision (row i has i + 1
    /// entries): Cov(weights) = (L L^T)^-1 (x) noise.
    pub precision_factor: Vec<Vec<f64>>,
    /// Residual covariance of the outputs (3 x 3 or 4 x 4).
    pub noise_covariance: Vec<Vec<f64>>,
    /// 0-based indices of the features the data left undetermined.
    pub undetermined: Vec<usize>,
    /// Whether counts outside `count_range` are clamped to it.
    pub clamp_to_range: bool,
    /// \[min, max\] of each count channel in the fitted data.
    pub count_range: [[f64; 2]; 3],
    /// The combinations of non-zero channels (1-based lists) in the fitted data.
    pub active_channel_sets: Vec<Vec<u8>>,
    /// The largest leverage of a training row.
    pub max_training_leverage: f64,
    /// How the model was fitted.
    pub fit: Option<FamilySummary>,
}

macro_rules! common_fields {
    ($(#[$meta:meta])* pub struct $name:ident { $($(#[$fmeta:meta])* pub $f:ident: $t:ty,)* }) => {
        $(#[$meta])*
        pub struct $name {
            $($(#[$fmeta])* pub $f: $t,)*
            /// The family that produced the model (`thesis27`, `poly3`, `ridge27`,
            /// `kernel`, ...).
            pub name: String,
            /// Warp of the counts.
            pub warp: WarpEntry,
            /// Per-channel divisor after the warp (> 0).
            pub input_scale: [f64; 3],
            /// What the outputs are.
            pub output: OutputEntry,
            /// Per feature, the weights of the outputs (3 observed length changes in m,
            /// or the 4 polar outputs).
            pub weights: Vec<Vec<f64>>,
            /// Rows of the lower-triangular factor L of the posterior precision (row i has
            /// i + 1 entries): Cov(weights) = (L L^T)^-1 (x) noise.
            pub precision_factor: Vec<Vec<f64>>,
            /// Residual covariance of the outputs (3 x 3 or 4 x 4).
            pub noise_covariance: Vec<Vec<f64>>,
            /// 0-based indices of the features the data left undetermined.
            #[serde(default)]
            pub undetermined: Vec<usize>,
            /// Whether counts outside `count_range` are clamped to it.
            pub clamp_to_range: bool,
            /// \[min, max\] of each count channel in the fitted data.
            pub count_range: [[f64; 2]; 3],
            /// The combinations of non-zero channels (1-based lists) in the fitted data.
            pub active_channel_sets: Vec<Vec<u8>>,
            /// The largest leverage of a training row.
            pub max_training_leverage: f64,
            /// How the model was fitted.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub fit: Option<FamilySummary>,
            /// The counts of the rows the model was fitted on, in data order: inverse
            /// kinematics keeps solutions inside their coverage envelope (as for
            /// `poly27`).
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub training_counts: Option<Vec<[f64; 3]>>,
        }

        impl $name {
            fn common(&self) -> CommonEntry {
                CommonEntry {
                    name: self.name.clone(),
                    warp: self.warp,
                    input_scale: self.input_scale,
                    output: self.output,
                    weights: self.weights.clone(),
                    precision_factor: self.precision_factor.clone(),
                    noise_covariance: self.noise_covariance.clone(),
                    undetermined: self.undetermined.clone(),
                    clamp_to_range: self.clamp_to_range,
                    count_range: self.count_range,
                    active_channel_sets: self.active_channel_sets.clone(),
                    max_training_leverage: self.max_training_leverage,
                    fit: self.fit.clone(),
                }
            }
        }
    };
}

common_fields! {
    /// A polynomial model (`family: "polynomial"`).
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct PolynomialEntry {
        /// Exponent triples of the monomials, in feature order.
        pub exponents: Vec<[u8; 3]>,
    }
}

common_fields! {
    /// A kernel model (`family: "kernel"`): features 1, z1, z2, z3, then one per centre.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct KernelEntry {
        /// Centres in z coordinates.
        pub centres: Vec<[f64; 3]>,
        /// Length scales (z units).
        pub length_scales: [f64; 3],
        /// Kernel signal variance (relative to the noise).
        pub signal_variance: f64,
        /// Largest distance of a training row to its nearest centre (length-scale units).
        pub max_training_distance: f64,
    }
}

fn common_of(model: &BasisModel<f64>, name: &str, fit: Option<FamilySummary>) -> CommonEntry {
    let p = model.terms();
    let k = model.output.len();
    CommonEntry {
        name: name.to_string(),
        warp: model.input.warp.into(),
        input_scale: model.input.scale,
        output: match model.output {
            Output::Observed => OutputEntry::Observed,
            Output::Polar { .. } => OutputEntry::Polar,
        },
        weights: model.weights[..p].iter().map(|w| w[..k].to_vec()).collect(),
        precision_factor: (0..p)
            .map(|i| {
                (0..=i)
                    .map(|j| model.precision_factor[packed_index(i, j)])
                    .collect()
            })
            .collect(),
        noise_covariance: model.noise[..k].iter().map(|r| r[..k].to_vec()).collect(),
        undetermined: (0..p).filter(|&k| model.is_undetermined(k)).collect(),
        clamp_to_range: model.clamp,
        count_range: model.domain.range,
        active_channel_sets: patterns_to_sets(model.domain.patterns),
        max_training_leverage: model.max_training_leverage,
        fit,
    }
}

fn model_of(
    common: &CommonEntry,
    basis: Basis<f64>,
    section: &Section<f64>,
) -> Result<BasisModel<f64>, String> {
    let p = basis.len();
    let output = match common.output {
        OutputEntry::Observed => Output::Observed,
        OutputEntry::Polar => Output::Polar {
            layout: Output::layout_of(section),
        },
    };
    let k = output.len();
    if p == 0 || p > MAX_TERMS {
        return Err(format!(
            "the model has {p} features; 1 to {MAX_TERMS} are supported"
        ));
    }
    if common.weights.len() != p || common.weights.iter().any(|w| w.len() != k) {
        return Err(format!("weights: expected {p} rows of {k} outputs"));
    }
    if common.noise_covariance.len() != k || common.noise_covariance.iter().any(|r| r.len() != k) {
        return Err(format!("noise_covariance: expected {k} x {k}"));
    }
    if common.precision_factor.len() != p
        || common
            .precision_factor
            .iter()
            .enumerate()
            .any(|(i, r)| r.len() != i + 1)
    {
        return Err(format!(
            "precision_factor: expected {p} rows of 1, 2, ..., {p} entries"
        ));
    }
    let mut weights = [[0.0; OUTPUTS]; MAX_TERMS];
    for (dst, src) in weights.iter_mut().zip(&common.weights) {
        dst[..k].copy_from_slice(src);
    }
    let mut noise = [[0.0; OUTPUTS]; OUTPUTS];
    for (dst, src) in noise.iter_mut().zip(&common.noise_covariance) {
        dst[..k].copy_from_slice(src);
    }
    let mut factor = [0.0; PACKED_LEN];
    for (i, row) in common.precision_factor.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            factor[packed_index(i, j)] = *v;
        }
    }
    let mut undetermined = 0u64;
    for &k in &common.undetermined {
        if k >= p {
            return Err(format!("undetermined: feature {k} does not exist"));
        }
        undetermined |= 1 << k;
    }
    let model = BasisModel {
        input: InputMap {
            warp: common.warp.into(),
            scale: common.input_scale,
        },
        basis,
        output,
        weights,
        precision_factor: factor,
        noise,
        undetermined,
        compresses: section.has_springs(),
        domain: CountDomain {
            range: common.count_range,
            patterns: sets_to_patterns(&common.active_channel_sets)?,
        },
        max_training_leverage: common.max_training_leverage,
        clamp: common.clamp_to_range,
    };
    model.validate().map_err(|e| e.to_string())?;
    Ok(model)
}

impl PolynomialEntry {
    /// The entry of a polynomial model; `None` for a kernel model.
    pub fn from_model(model: &BasisModel<f64>, name: &str, fit: Option<FamilySummary>) -> Option<Self> {
        let Basis::Monomials(b) = &model.basis else {
            return None;
        };
        let c = common_of(model, name, fit);
        Some(Self {
            exponents: b.exponents[..b.len].to_vec(),
            name: c.name,
            warp: c.warp,
            input_scale: c.input_scale,
            output: c.output,
            weights: c.weights,
            precision_factor: c.precision_factor,
            noise_covariance: c.noise_covariance,
            undetermined: c.undetermined,
            clamp_to_range: c.clamp_to_range,
            count_range: c.count_range,
            active_channel_sets: c.active_channel_sets,
            max_training_leverage: c.max_training_leverage,
            fit: c.fit,
            training_counts: None,
        })
    }

    /// The model on `section` (whose springs and, for polar outputs, layout it takes).
    pub fn to_model(&self, section: &Section<f64>) -> Result<BasisModel<f64>, String> {
        let b = MonomialBasis::new(&self.exponents).ok_or_else(|| {
            format!(
                "exponents: at most {MAX_TERMS} monomials with exponents up to {}",
                MonomialBasis::MAX_EXPONENT
            )
        })?;
        model_of(&self.common(), Basis::Monomials(b), section)
    }
}

impl KernelEntry {
    /// The entry of a kernel model; `None` for a polynomial model.
    pub fn from_model(model: &BasisModel<f64>, name: &str, fit: Option<FamilySummary>) -> Option<Self> {
        let Basis::Kernel(k) = &model.basis else {
            return None;
        };
        let c = common_of(model, name, fit);
        Some(Self {
            centres: k.centres[..k.len].to_vec(),
            length_scales: k.length_scales,
            signal_variance: k.signal_variance,
            max_training_distance: k.max_training_distance,
            name: c.name,
            warp: c.warp,
            input_scale: c.input_scale,
            output: c.output,
            weights: c.weights,
            precision_factor: c.precision_factor,
            noise_covariance: c.noise_covariance,
            undetermined: c.undetermined,
            clamp_to_range: c.clamp_to_range,
            count_range: c.count_range,
            active_channel_sets: c.active_channel_sets,
            max_training_leverage: c.max_training_leverage,
            fit: c.fit,
            training_counts: None,
        })
    }

    /// The model on `section` (whose springs it takes).
    pub fn to_model(&self, section: &Section<f64>) -> Result<BasisModel<f64>, String> {
        if self.centres.len() > MAX_CENTRES {
            return Err(format!(
                "centres: at most {MAX_CENTRES}, found {}",
                self.centres.len()
            ));
        }
        let mut centres = [[0.0; 3]; MAX_CENTRES];
        centres[..self.centres.len()].copy_from_slice(&self.centres);
        let basis = Basis::Kernel(KernelBasis {
            centres,
            len: self.centres.len(),
            length_scales: self.length_scales,
            signal_variance: self.signal_variance,
            max_training_distance: self.max_training_distance,
        });
        debug_assert_eq!(basis.len(), KERNEL_TREND_TERMS + self.centres.len());
        model_of(&self.common(), basis, section)
    }
}
