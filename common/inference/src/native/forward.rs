//! The native forward pass of one window, on buffers sized once for the network: no heap
//! allocation per call.

use pulp::{Simd, WithSimd};

use super::kernels::{
    Head, add_in_place, add_layer_norm, affine, attend, attend_two, gelu_in_place, normalise,
    softmax_in_place,
};
use super::weights::{HaptrWeights, ModalityAttention};

/// Every intermediate value of one window, allocated at load.
#[derive(Debug, Clone)]
pub struct HaptrScratch {
    /// `L x C`, the z-scored window.
    z: Vec<f32>,
    /// `L x (C + M)`, the encoder's input (z and the attended values).
    encoder_input: Vec<f32>,
    /// `L x M`, each modality's squeezed series, then the MAL's queries, contexts.
    series: Vec<f32>,
    queries: Vec<f32>,
    context: Vec<f32>,
    /// `M x M`: the MAL's keys and values (one row per modality).
    keys: Vec<f32>,
    values: Vec<f32>,
    /// `L x D`, the encoder's state.
    x: Vec<f32>,
    /// `L x 3D`, query, key, value.
    qkv: Vec<f32>,
    /// `D x L`, keys and values feature-major (each head's features contiguous over time).
    keys_t: Vec<f32>,
    values_t: Vec<f32>,
    /// `2 x L`, two queries' scores.
    scores: Vec<f32>,
    /// `L x D`, the heads' contexts, then a sublayer's output.
    heads: Vec<f32>,
    sublayer: Vec<f32>,
    /// `L x F`, the feed-forward's hidden layer.
    hidden: Vec<f32>,
    /// `L`, the pooled time steps.
    pooled: Vec<f32>,
}

impl HaptrScratch {
    pub fn new(w: &HaptrWeights) -> Self {
        let (l, c, m, d) = (w.length, w.channels, w.modalities(), w.width());
        Self {
            z: vec![0.0; l * c],
            encoder_input: vec![0.0; l * (c + m)],
            series: vec![0.0; l * m],
            queries: vec![0.0; l * m],
            context: vec![0.0; l * m],
            keys: vec![0.0; m * m],
            values: vec![0.0; m * m],
            x: vec![0.0; l * d],
            qkv: vec![0.0; l * 3 * d],
            keys_t: vec![0.0; d * l],
            values_t: vec![0.0; d * l],
            scores: vec![0.0; 2 * l],
            heads: vec![0.0; l * d],
            sublayer: vec![0.0; l * d],
            hidden: vec![0.0; l * w.feed_forward()],
            pooled: vec![0.0; l],
        }
    }
}

/// One window through the network: `window` raw `L x C`; writes `probabilities` (classes) and,
/// with the MAL, `modality_weights` (`L x M`).
pub struct Forward<'a> {
    pub weights: &'a HaptrWeights,
    pub scratch: &'a mut HaptrScratch,
    pub window: &'a [f32],
    pub probabilities: &'a mut [f32],
    pub modality_weights: &'a mut [f32],
}

impl WithSimd for Forward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let Forward {
            weights: w,
            scratch: t,
            window,
            probabilities,
            modality_weights,
        } = self;
        let (l, c, d) = (w.length, w.channels, w.width());
        normalise(window, &w.input_mean, &w.input_std, &mut t.z);
        let encoder_input: &[f32] = match &w.attention {
            Some(mal) => {
                modality_attention(s, mal, l, c, t, modality_weights);
                &t.encoder_input
            }
            None => &t.z,
        };
        affine(s, encoder_input, &w.embedding, &mut t.x);
        add_layer_norm(s, &mut t.x, &[], &w.embedding_norm);
        add_in_place(s, &mut t.x, &w.positions);

        for layer in &w.layers {
            affine(s, &t.x, &layer.qkv, &mut t.qkv);
            for (step, row) in t.qkv.chunks_exact(3 * d).enumerate() {
                for f in 0..d {
                    t.keys_t[f * l + step] = row[d + f];
                    t.values_t[f * l + step] = row[2 * d + f];
                }
            }
            let head_width = d / layer.heads;
            // Head h: its features in a query row, and its keys and values.
            let (keys_t, values_t) = (&t.keys_t, &t.values_t);
            let head = |h: usize| {
                let span = h * head_width * l..(h + 1) * head_width * l;
                let view = Head {
                    keys: &keys_t[span.clone()],
                    values: &values_t[span],
                    length: l,
                };
                (h * head_width..(h + 1) * head_width, view)
            };
            // Queries two by two (see `attend_two`), the last one alone when L is odd.
            let rows = t.qkv.chunks_exact(2 * 3 * d);
            let last_row = rows.remainder();
            let mut contexts = t.heads.chunks_exact_mut(2 * d);
            for (rows, contexts) in rows.zip(&mut contexts) {
                let (first, second) = rows.split_at(3 * d);
                let (first_context, second_context) = contexts.split_at_mut(d);
                for h in 0..layer.heads {
                    let (f, view) = head(h);
                    let queries = [&first[f.clone()], &second[f.clone()]];
                    let outputs = [&mut first_context[f.clone()], &mut second_context[f]];
                    attend_two(s, view, queries, &mut t.scores, outputs);
                }
            }
            let last_context = contexts.into_remainder();
            if !last_row.is_empty() {
                for h in 0..layer.heads {
                    let (f, view) = head(h);
                    attend(s, view, &last_row[f.clone()], &mut t.scores, &mut last_context[f]);
                }
            }
            affine(s, &t.heads, &layer.output, &mut t.sublayer);
            add_layer_norm(s, &mut t.x, &t.sublayer, &layer.norm_1);
            affine(s, &t.x, &layer.inner, &mut t.hidden);
            gelu_in_place(s, &mut t.hidden);
            affine(s, &t.hidden, &layer.outer, &mut t.sublayer);
            add_layer_norm(s, &mut t.x, &t.sublayer, &layer.norm_2);
        }
        add_layer_norm(s, &mut t.x, &[], &w.final_norm);
        let inverse_width = 1.0 / d as f32;
        for (pooled, row) in t.pooled.iter_mut().zip(t.x.chunks_exact(d)) {
            *pooled = super::kernels::sum(s, row) * inverse_width;
        }
        if let Some(norm) = &w.head_norm {
            for ((p, scale), shift) in t.pooled.iter_mut().zip(&norm.scale).zip(&norm.shift) {
                *p = *p * scale + shift;
            }
        }
        affine(s, &t.pooled, &w.classifier, probabilities);
        softmax_in_place(probabilities);
    }
}

/// The Modality Attention Layer: fills `t.encoder_input` (z and the attended values side by
/// side) and `weights` (`L x M`). `M` is 2 to 8, so this is scalar code; it is a few percent
/// of the window.
#[inline(always)]
fn modality_attention<S: Simd>(
    s: S,
    mal: &ModalityAttention,
    l: usize,
    c: usize,
    t: &mut HaptrScratch,
    weights: &mut [f32],
) {
    let m = mal.squeeze.len();
    for (step, z) in t.z.chunks_exact(c).enumerate() {
        for (j, squeeze) in mal.squeeze.iter().enumerate() {
            let channels = &z[squeeze.start..squeeze.start + squeeze.width];
            let linear = &squeeze.linear;
            let value = linear.bias[0]
                + channels
                    .iter()
                    .zip(&linear.weight)
                    .map(|(x, w)| x * w)
                    .sum::<f32>();
            t.series[step * m + j] = value * squeeze.norm.scale[0] + squeeze.norm.shift[0];
        }
    }
    gelu_in_place(s, &mut t.series);
    affine(s, &t.series, &mal.query, &mut t.queries);
    // Keys and values: each modality's whole series (a column of `series`) through `L -> M`.
    for (j, (key, value)) in t
        .keys
        .chunks_exact_mut(m)
        .zip(t.values.chunks_exact_mut(m))
        .enumerate()
    {
        key.copy_from_slice(&mal.key.bias);
        value.copy_from_slice(&mal.value.bias);
        for step in 0..l {
            let x = t.series[step * m + j];
            let (wk, wv) = (
                &mal.key.weight[step * m..(step + 1) * m],
                &mal.value.weight[step * m..(step + 1) * m],
            );
            for i in 0..m {
                key[i] += x * wk[i];
                value[i] += x * wv[i];
            }
        }
    }
    let inverse_scale = 1.0 / mal.scale;
    for (q, w) in t.queries.chunks_exact(m).zip(weights.chunks_exact_mut(m)) {
        for (w, key) in w.iter_mut().zip(t.keys.chunks_exact(m)) {
            *w = q.iter().zip(key).map(|(a, b)| a * b).sum::<f32>() * inverse_scale;
        }
        softmax_in_place(w);
    }
    for (w, context) in weights.chunks_exact(m).zip(t.context.chunks_exact_mut(m)) {
        context.fill(0.0);
        for (&p, value) in w.iter().zip(t.values.chunks_exact(m)) {
            for (c, v) in context.iter_mut().zip(value) {
                *c += p * v;
            }
        }
    }
    // The attended values go straight into the encoder input's last M columns.
    let width = c + m;
    for ((input, z), context) in t
        .encoder_input
        .chunks_exact_mut(width)
        .zip(t.z.chunks_exact(c))
        .zip(t.context.chunks_exact(m))
    {
        input[..c].copy_from_slice(z);
        let attended = &mut input[c..];
        attended.copy_from_slice(&mal.output.bias);
        for (&x, row) in context.iter().zip(mal.output.weight.chunks_exact(m)) {
            for (a, w) in attended.iter_mut().zip(row) {
                *a += x * w;
            }
        }
    }
}
