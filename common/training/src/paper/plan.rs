//! What `terrain paper` runs: the paper's methods and variants (Table 1's rows, `--only`
//! choosing among them) and the perturbation sweeps of Figs. 11 and 12.

use serde::Serialize;

use crate::haptr2::Variant;
use crate::model_args::{ModelArgs, ModelKind};

/// One row of Table 1: a method and variant, and how to make it.
#[derive(Debug, Clone)]
pub(super) struct Method {
    /// The model's display name (`haptr2-light-nomal`), which its metadata must give.
    pub(super) name: &'static str,
    pub(super) spec: ModelArgs,
}

pub(super) fn method(
    name: &'static str,
    kind: ModelKind,
    variant: Variant,
    set: impl FnOnce(&mut ModelArgs),
) -> Method {
    let mut spec = ModelArgs {
        kind,
        variant,
        ..ModelArgs::default()
    };
    set(&mut spec);
    Method { name, spec }
}

pub(super) const WITH_MAL: &str = "haptr2-light";
pub(super) const WITHOUT_MAL: &str = "haptr2-light-nomal";

/// The paper's methods and variants. Epoch budgets are what a 2-core machine affords; each
/// network is chosen on validation, so a budget bounds the training, not the choice.
pub(super) fn methods(quick: bool) -> Vec<Method> {
    use ModelKind::*;
    use Variant::*;
    if quick {
        let one_epoch = |m: &mut ModelArgs| m.epochs = 1;
        return vec![
            method(WITH_MAL, Haptr2, Light, one_epoch),
            method(WITHOUT_MAL, Haptr2, Light, |m| {
                m.epochs = 1;
                m.no_mal = true;
            }),
            method("tcn-light", Tcn, Light, one_epoch),
            method("cnn-rnn-standard", CnnRnn, Light, one_epoch),
            method("dtw-knn-band-16", DtwKnn, Light, |m| m.band = Some(16)),
            method("rocket-per-channel", Rocket, Light, |m| m.kernels = 200),
            method("minirocket-multivariate", Minirocket, Light, |m| m.features = 840),
        ];
    }
    let epochs = |n: usize| move |m: &mut ModelArgs| m.epochs = n;
    vec![
        method(WITH_MAL, Haptr2, Light, epochs(30)),
        method(WITHOUT_MAL, Haptr2, Light, |m| {
            m.epochs = 30;
            m.no_mal = true;
        }),
        method("haptr2-base", Haptr2, Base, epochs(6)),
        method("haptr2-large", Haptr2, Large, epochs(3)),
        method("haptr-light", Haptr, Light, epochs(10)),
        method("haptr-base", Haptr, Base, epochs(6)),
        method("tcn-light", Tcn, Light, epochs(10)),
        method("tcn-base", Tcn, Base, epochs(20)),
        method("tcn-large", Tcn, Large, epochs(4)),
        method("cnn-rnn-standard", CnnRnn, Light, epochs(6)),
        method("dtw-knn-full", DtwKnn, Light, |_| {}),
        method("dtw-knn-band-16", DtwKnn, Light, |m| m.band = Some(16)),
        method("rocket-per-channel", Rocket, Light, |_| {}),
        method("minirocket-multivariate", Minirocket, Light, |_| {}),
    ]
}

/// The rows `--only` names (all of them without it); an unknown name, or a choice without both
/// HAPTR2 Light variants, is refused.
pub(super) fn chosen_methods(all: Vec<Method>, only: &[String]) -> Result<Vec<Method>, String> {
    if only.is_empty() {
        return Ok(all);
    }
    let known: Vec<&str> = all.iter().map(|m| m.name).collect();
    if let Some(unknown) = only.iter().find(|n| !known.contains(&n.as_str())) {
        return Err(format!(
            "--only {unknown}: not a method of this run; the methods are {}",
            known.join(", ")
        ));
    }
    for needed in [WITH_MAL, WITHOUT_MAL] {
        if !only.iter().any(|n| n == needed) {
            return Err(format!(
                "--only must include {needed}: the sweeps compare {WITH_MAL} with {WITHOUT_MAL}"
            ));
        }
    }
    Ok(all
        .into_iter()
        .filter(|m| only.iter().any(|n| n == m.name))
        .collect())
}

/// The publisher's perturbations the paper sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum Perturbation {
    /// A payload: added in stance only (`--load`).
    Load,
    /// Uniform noise (`--noise`).
    Noise,
}

impl Perturbation {
    /// The publisher's option, without its dashes.
    pub(super) fn option(self) -> &'static str {
        match self {
            Perturbation::Load => "load",
            Perturbation::Noise => "noise",
        }
    }
}

/// A perturbation swept over its values, as the publisher applies it.
#[derive(Debug, Clone, Serialize)]
pub(super) struct Sweep {
    /// `load-force`, `noise-torque`: names the runs and the figures' panels.
    pub(super) key: String,
    pub(super) kind: Perturbation,
    pub(super) modality: &'static str,
    pub(super) values: Vec<f64>,
}

impl Sweep {
    pub(super) fn new(kind: Perturbation, modality: &'static str, values: Vec<f64>) -> Self {
        Self {
            key: format!("{}-{modality}", kind.option()),
            kind,
            modality,
            values,
        }
    }

    pub(super) fn describe(&self) -> String {
        match self.kind {
            Perturbation::Load => format!("load on {} in stance", self.modality),
            Perturbation::Noise => format!("uniform noise on {}", self.modality),
        }
    }
}

/// The paper's Figs. 11 and 12: a payload of up to 2 standard deviations on the forces, and
/// uniform noise of range up to 0.25 on the forces, then the torques.
pub(super) fn sweeps(quick: bool) -> Vec<Sweep> {
    let steps = |high: f64, n: usize| {
        (0..n)
            .map(|i| high * i as f64 / (n - 1) as f64)
            .collect::<Vec<_>>()
    };
    let (load, noise) = if quick { (3, 3) } else { (9, 6) };
    vec![
        Sweep::new(Perturbation::Load, "force", steps(2.0, load)),
        Sweep::new(Perturbation::Noise, "force", steps(0.25, noise)),
        Sweep::new(Perturbation::Noise, "torque", steps(0.25, noise)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(methods: &[Method]) -> Vec<&'static str> {
        methods.iter().map(|m| m.name).collect()
    }

    #[test]
    fn only_keeps_the_named_rows_in_table_order() {
        let only = ["tcn-light", WITHOUT_MAL, WITH_MAL].map(String::from);
        let chosen = chosen_methods(methods(false), &only).unwrap();
        assert_eq!(names(&chosen), vec![WITH_MAL, WITHOUT_MAL, "tcn-light"]);
        assert_eq!(chosen_methods(methods(false), &[]).unwrap().len(), 14);
    }

    #[test]
    fn only_refuses_unknown_names_and_a_choice_without_both_light_variants() {
        let unknown = chosen_methods(methods(false), &[WITH_MAL.into(), "haptr9".into()]).unwrap_err();
        assert!(
            unknown.contains("haptr9") && unknown.contains("minirocket-multivariate"),
            "{unknown}"
        );
        let one = chosen_methods(methods(false), &[WITH_MAL.into()]).unwrap_err();
        assert!(one.contains(WITHOUT_MAL), "{one}");
    }
}
