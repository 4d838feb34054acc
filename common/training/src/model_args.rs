//! Which model to make and how: the options `terrain train`, `terrain cv` and `terrain paper`
//! share, declared once.

use terrain_classical::Band;

use crate::augment::Augmentation;
use crate::classical::ClassicalSpec;
use crate::haptr2::Variant;
use crate::network::Architecture;

/// The architectures the tool trains or fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelKind {
    Haptr2,
    /// HAPTR (v1): learned positional embedding, no MAL, no BatchNorm head.
    Haptr,
    /// Temporal convolutional network (Light / Base / Large as in SPEC 4.3).
    Tcn,
    /// Convolutional residual blocks and two bidirectional GRU layers (one size).
    CnnRnn,
    /// k-nearest neighbours under multivariate DTW (a classical model file).
    DtwKnn,
    /// ROCKET, every kernel on every channel, with a ridge head (a classical model file).
    Rocket,
    /// MiniRocket, multivariate, with a ridge head (a classical model file).
    Minirocket,
}

/// Which model to make and how: what `terrain train` and `terrain cv` share.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    #[arg(long = "model", value_enum, default_value_t = ModelKind::Haptr2)]
    pub kind: ModelKind,
    #[arg(long, value_enum, default_value_t = Variant::Light)]
    pub variant: Variant,
    /// Without the Modality Attention Layer.
    #[arg(long)]
    pub no_mal: bool,
    /// DTW-KNN: neighbours that vote.
    #[arg(long, default_value_t = 3)]
    pub k: usize,
    /// DTW-KNN: Sakoe-Chiba band radius in samples (default: the full window, as the paper).
    #[arg(long)]
    pub band: Option<usize>,
    /// ROCKET: random kernels, each applied to every channel.
    #[arg(long, default_value_t = 10_000)]
    pub kernels: usize,
    /// MiniRocket: features (rounded down to a multiple of 84).
    #[arg(long, default_value_t = 10_000)]
    pub features: usize,
    #[arg(long, default_value_t = 40)]
    pub epochs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    /// Stop after this many epochs without a better validation accuracy.
    #[arg(long, default_value_t = 10)]
    pub patience: usize,
    /// How the networks' training batches are perturbed.
    #[command(flatten)]
    pub augmentation: Augmentation,
}

impl Default for ModelArgs {
    /// The command line's defaults, from the one place that declares them.
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Defaults {
            #[command(flatten)]
            spec: ModelArgs,
        }
        <Defaults as clap::Parser>::parse_from(["terrain"]).spec
    }
}

impl ModelArgs {
    /// The model file's extension: ONNX for networks, safetensors for classical models.
    pub fn file_extension(&self) -> &'static str {
        match self.classical_spec() {
            Some(_) => "safetensors",
            None => "onnx",
        }
    }

    pub fn classical_spec(&self) -> Option<ClassicalSpec> {
        match self.kind {
            ModelKind::Haptr2 | ModelKind::Haptr | ModelKind::Tcn | ModelKind::CnnRnn => None,
            ModelKind::DtwKnn => Some(ClassicalSpec::DtwKnn {
                k: self.k,
                band: self.band.map_or(Band::Full, |radius| Band::SakoeChiba { radius }),
            }),
            ModelKind::Rocket => Some(ClassicalSpec::Rocket {
                kernels: self.kernels,
                seed: self.seed,
            }),
            ModelKind::Minirocket => Some(ClassicalSpec::MiniRocket {
                features: self.features,
                seed: self.seed,
            }),
        }
    }

    pub(crate) fn architecture(&self) -> Option<Architecture> {
        match self.kind {
            ModelKind::Haptr2 => Some(Architecture::Haptr2),
            ModelKind::Haptr => Some(Architecture::HaptrV1),
            ModelKind::Tcn => Some(Architecture::Tcn),
            ModelKind::CnnRnn => Some(Architecture::CnnRnn),
            ModelKind::DtwKnn | ModelKind::Rocket | ModelKind::Minirocket => None,
        }
    }
}
