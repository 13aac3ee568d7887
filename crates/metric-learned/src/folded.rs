//! The built-in inference of the project's own distance networks: the
//! trained MLP's weights with its BatchNorm layers and its input and output
//! scaling folded into the linear layers, beside the TorchScript model
//! (`MODEL.folded.ot`, written by [`crate::train()`]; the project's own
//! checksummed container, so libtorch never parses it).
//!
//! The TorchScript model stays the contract: any model of the right
//! signature loads without this file. When the file is there, belongs to
//! the model (its FNV-1a 64 is recorded in it) and gives the model's own
//! answers on a set of probe rows, [`crate::LearnedMetric`] runs these
//! weights instead: one `addmm` and an in-place ReLU a layer, with no
//! BatchNorm pass, no scaling passes and no interpreter (10-25 % more
//! throughput than the TorchScript model on 2 cores; `docs/benchmarks.md`),
//! and with the large layers in bfloat16 it screens pairs for
//! [`crate::LearnedScreenedKnn`]. A
//! file that fails any check is set aside with a warning and the model
//! runs as TorchScript: slower, never different.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use tch::{Device, Kind, Tensor};

/// The weights of an MLP `x -> relu(W_1 (x - m) + b_1) -> ... -> W_L h + b_L`,
/// as plain `f32` rows (so the metric stays `Sync`; tensors are made per
/// call).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct FoldedMlp {
    /// Subtracted from the input first (the training inputs' mean).
    in_mean: Vec<f32>,
    /// Each layer's `[out, in]` weights, row-major, and `[out]` bias.
    layers: Vec<(Vec<f32>, Vec<f32>, [usize; 2])>,
}

/// The output layer is run padded to a multiple of this many outputs: a
/// 128 x 3 product of 2,048 rows took 2.5x the time of a 128 x 16 one
/// (MKL on this machine's Zen 4).
const OUT_PAD: i64 = 16;

/// The first layer's share of each of a set of states, as the `from` of
/// a pair (bias included) and as its `to`: [`FoldedMlp::first_layer`].
/// Only the shares asked for are stored, one row each.
pub(crate) struct FirstLayer {
    /// The shares, `[rows + room, out]`.
    table: Tensor,
    out: usize,
    /// Rows of its own states' shares; the room after them takes a
    /// block's sources ([`FirstLayer::set_sources`]).
    rows: usize,
    /// Each state's row as the `from` of a pair, and as its `to`
    /// ([`NO_ROW`]: not computed).
    from_row: Vec<u32>,
    to_row: Vec<u32>,
}

/// A share that was not computed.
const NO_ROW: u32 = u32::MAX;

impl FirstLayer {
    /// Makes the `from` shares of `sources` (a block's sources, which
    /// have no `to` shares) this table's, in its room: a pair `(a, b)` is
    /// then source `a`'s `from` and this table's state `b`'s `to`. Its
    /// own `from` shares, and an earlier block's sources, are forgotten.
    pub(crate) fn set_sources(&mut self, sources: &FirstLayer) -> Result<(), String> {
        let room = self.table.size()[0] as usize - self.rows;
        if sources.out != self.out
            || sources.rows > room
            || sources.to_row.iter().any(|&r| r != NO_ROW)
        {
            return Err(format!(
                "{} sources of {} ({} as a to) for room for {room} of {}",
                sources.rows,
                sources.out,
                sources.to_row.iter().filter(|&&r| r != NO_ROW).count(),
                self.out
            ));
        }
        if sources.rows > 0 {
            self.table
                .narrow(0, self.rows as i64, sources.rows as i64)
                .f_copy_(&sources.table.narrow(0, 0, sources.rows as i64))
                .map_err(|e| e.to_string())?;
        }
        self.from_row.clear();
        self.from_row.extend(sources.from_row.iter().map(|&r| {
            if r == NO_ROW {
                NO_ROW
            } else {
                r + self.rows as u32
            }
        }));
        Ok(())
    }

    /// Bytes the shares of `shares` states' sides take in a layer `out`
    /// wide.
    pub(crate) fn bytes(shares: usize, out: usize) -> usize {
        shares
            .saturating_mul(out)
            .saturating_mul(std::mem::size_of::<f32>())
    }
}

/// Shares computed on one thread at least: below this, a second thread
/// costs more than it saves.
const SHARES_PER_THREAD: usize = 512;

/// Shares computed at a time before they are copied into the table.
const TABLE_CHUNK_ROWS: usize = 8_192;

/// A state's share as the `from` of a pair ([`FoldedMlp::first_layer`]).
pub(crate) const AS_FROM: u8 = 1;
/// A state's share as the `to` of a pair.
pub(crate) const AS_TO: u8 = 2;

/// Outputs of the first layer summed at once, in registers (8 of the
/// baseline x86-64's 16 vector registers).
const SHARE_LANES: usize = 16;

/// The file's magic bytes and format version.
const MAGIC: &[u8; 8] = b"KSPFOLD\0";
const VERSION: u32 = 1;

/// The file's payload (bincode): the TorchScript model's FNV-1a 64, then
/// the weights.
#[derive(Serialize, Deserialize)]
struct FileBody {
    model_checksum: u64,
    mlp: FoldedMlp,
}

/// The most layers a folded file may hold.
const MAX_LAYERS: usize = 64;

impl FoldedMlp {
    /// The folded file beside a model.
    pub(crate) fn path_for(model: &Path) -> PathBuf {
        model.with_extension("folded.ot")
    }

    /// A network from its parts: the input mean and each layer's `[out,
    /// in]` weights and bias.
    #[cfg(test)]
    pub(crate) fn from_parts(
        in_mean: Vec<f32>,
        layers: Vec<(Vec<f32>, Vec<f32>, [usize; 2])>,
    ) -> Result<Self, String> {
        let f = Self { in_mean, layers };
        f.validate()?;
        Ok(f)
    }

    /// The training inputs' mean, one value an input.
    pub(crate) fn in_mean(&self) -> &[f32] {
        &self.in_mean
    }

    /// Inputs it takes.
    pub(crate) fn n_in(&self) -> usize {
        self.in_mean.len()
    }

    /// Outputs of its first layer: a share's width.
    pub(crate) fn first_width(&self) -> usize {
        self.layers[0].2[0]
    }

    /// Outputs it gives.
    pub(crate) fn n_out(&self) -> usize {
        self.layers.last().map_or(0, |l| l.2[0])
    }

    /// Folds a trained network, all in `f64`: linear layers `(W, b)`, each
    /// hidden one followed by a BatchNorm `(gamma, beta, mean, var, eps)`
    /// and a ReLU; inputs normalised by `(x - in_mean) / in_std` before,
    /// outputs scaled by `y * out_std + out_mean` after.
    pub(crate) fn fold(
        in_mean: &Tensor,
        in_std: &Tensor,
        hidden: &[(Tensor, Tensor, [Tensor; 4], f64)],
        last: (&Tensor, &Tensor),
        out_mean: &Tensor,
        out_std: &Tensor,
    ) -> Result<Self, String> {
        let d = |t: &Tensor| t.detach().to_kind(Kind::Double).to_device(Device::Cpu);
        let rows = |t: &Tensor| -> Result<Vec<f32>, String> {
            Vec::<f32>::try_from(t.to_kind(Kind::Float).contiguous().view([-1]))
                .map_err(|e| e.to_string())
        };
        let mut layers = Vec::with_capacity(hidden.len() + 1);
        for (i, (w, b, [gamma, beta, mean, var], eps)) in hidden.iter().enumerate() {
            let mut w = d(w);
            if i == 0 {
                w /= d(in_std).unsqueeze(0);
            }
            let s = d(gamma) / (d(var) + *eps).sqrt();
            let w = &w * s.unsqueeze(1);
            let b = (d(b) - d(mean)) * &s + d(beta);
            let size = w.size();
            layers.push((rows(&w)?, rows(&b)?, [size[0] as usize, size[1] as usize]));
        }
        let mut w = d(last.0);
        if hidden.is_empty() {
            w /= d(in_std).unsqueeze(0);
        }
        let w = &w * d(out_std).unsqueeze(1);
        let b = d(last.1) * d(out_std) + d(out_mean);
        let size = w.size();
        layers.push((rows(&w)?, rows(&b)?, [size[0] as usize, size[1] as usize]));
        let folded = Self {
            in_mean: rows(&d(in_mean))?,
            layers,
        };
        folded.validate()?;
        Ok(folded)
    }

    /// Shapes chain from the input to the output, every value is finite.
    fn validate(&self) -> Result<(), String> {
        if self.layers.is_empty() || self.layers.len() > MAX_LAYERS {
            return Err(format!("{} layers", self.layers.len()));
        }
        let mut width = self.in_mean.len();
        for (i, (w, b, [out, inp])) in self.layers.iter().enumerate() {
            if *inp != width || w.len() != out * inp || b.len() != *out || *out == 0 {
                return Err(format!(
                    "layer {i} is {out} x {inp} with {} weights and {} biases after a width of {width}",
                    w.len(),
                    b.len()
                ));
            }
            width = *out;
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(&self.in_mean) || !self.layers.iter().all(|(w, b, _)| finite(w) && finite(b)) {
            return Err("a weight is not finite".into());
        }
        Ok(())
    }

    /// Each layer's weights ([in, out]: the transpose the product takes),
    /// bias and activations' buffer of `batch` rows, in its precision
    /// (with `screen`, the hidden layers after the first in bfloat16).
    /// The output layer padded with zero rows to a multiple of
    /// [`OUT_PAD`] outputs, the padding dropped after.
    fn tensors(&self, batch: i64, screen: bool) -> Vec<(Tensor, Tensor, Tensor)> {
        let last = self.layers.len() - 1;
        self.layers
            .iter()
            .enumerate()
            .map(|(i, (w, b, [out, inp]))| {
                let kind = if screen && i != 0 && i != last {
                    Kind::BFloat16
                } else {
                    Kind::Float
                };
                let (out, inp) = (*out as i64, *inp as i64);
                let mut w = Tensor::from_slice(w).view([out, inp]);
                let mut b = Tensor::from_slice(b);
                let width = if i == last {
                    (out + OUT_PAD - 1) / OUT_PAD * OUT_PAD
                } else {
                    out
                };
                if width > out {
                    let zeros = |shape: &[i64]| Tensor::zeros(shape, (Kind::Float, Device::Cpu));
                    w = Tensor::cat(&[w, zeros(&[width - out, inp])], 0);
                    b = Tensor::cat(&[b, zeros(&[width - out])], 0);
                }
                (
                    w.to_kind(kind).tr(),
                    b.to_kind(kind),
                    Tensor::empty([batch, width], (kind, Device::Cpu)),
                )
            })
            .collect()
    }

    /// Runs activations `h` of `rows` rows through `layers` from layer
    /// `first` on, each into its buffer (the last pass may be shorter: a
    /// narrowed view); returns the outputs as rows.
    fn forward_from(
        &self,
        layers: &[(Tensor, Tensor, Tensor)],
        first: usize,
        mut h: Tensor,
        rows: i64,
    ) -> Result<Vec<f32>, String> {
        let last = layers.len() - 1;
        let y = tch::no_grad(|| {
            for (i, (w, b, buf)) in layers.iter().enumerate().skip(first) {
                if h.kind() != w.kind() {
                    h = h.to_kind(w.kind());
                }
                let mut next = buf.narrow(0, 0, rows);
                let _ = b.addmm_out(&next, &h, w);
                if i < last {
                    let _ = next.relu_();
                }
                h = next;
            }
            h.narrow(1, 0, self.n_out() as i64)
        });
        Vec::<f32>::try_from(&y.contiguous().view([-1])).map_err(|e| e.to_string())
    }

    /// Runs `rows x n_in` inputs (row-major) in passes of `batch_rows`;
    /// returns `rows x n_out`.
    pub(crate) fn run(&self, inputs: &[f32], batch_rows: usize) -> Result<Vec<f32>, String> {
        let n_in = self.n_in();
        let n_rows = inputs.len() / n_in.max(1);
        let mean = Tensor::from_slice(&self.in_mean);
        let batch = batch_rows.max(1).min(n_rows.max(1)) as i64;
        let layers = self.tensors(batch, false);
        let mut out = Vec::with_capacity(n_rows * self.n_out());
        for chunk in inputs.chunks(batch_rows.max(1) * n_in) {
            let rows = (chunk.len() / n_in) as i64;
            let mut h = Tensor::from_slice(chunk).view([rows, n_in as i64]);
            let _ = h.g_sub_(&mean);
            out.extend(self.forward_from(&layers, 0, h, rows)?);
        }
        Ok(out)
    }

    /// The first layer's share of each of `n` states (`n x n_in / 2`,
    /// row-major): as the `from` of a pair, bias included, and as its
    /// `to`, since `W_1 ([a, b] - m) + b_1 = (W_a (a - m_a) + b_1) + W_b
    /// (b - m_b)`. Pairs among these states then cost the first layer an
    /// addition ([`FoldedMlp::run_pairs`]): each state's share is
    /// computed once, not once for every pair it is in. Each share is
    /// summed in `f64` in one fixed order, so it does not depend on which
    /// other states are in the set, nor on the threads that compute them
    /// (those of libtorch's setting, from [`SHARES_PER_THREAD`] shares a
    /// thread).
    ///
    /// `sides` says which shares each state needs ([`AS_FROM`] and/or
    /// [`AS_TO`]); empty: both, for every state. A query's endpoint joined
    /// to 512 nodes needs one share of each (half the work).
    pub(crate) fn first_layer(&self, states: &[f32], sides: &[u8]) -> Result<FirstLayer, String> {
        self.first_layer_with_room(states, sides, 0)
    }

    /// [`FoldedMlp::first_layer`] with `room` more rows in its table, for
    /// the sources of one block after another ([`FirstLayer::set_sources`]).
    pub(crate) fn first_layer_with_room(
        &self,
        states: &[f32],
        sides: &[u8],
        room: usize,
    ) -> Result<FirstLayer, String> {
        let half = self.n_in() / 2;
        let n = states.len() / half.max(1);
        if half == 0 || states.len() != n * half {
            return Err(format!(
                "{} values are not whole states of {half}",
                states.len()
            ));
        }
        if !sides.is_empty() && sides.len() != n {
            return Err(format!("{} sides for {n} states", sides.len()));
        }
        if n >= NO_ROW as usize / 2 {
            return Err(format!("{n} states are too many for one table"));
        }
        let (w, _, [out, inp]) = &self.layers[0];
        let (out, inp) = (*out, *inp);
        // The weights by input (`[in, out]`), so that one input's term is
        // added to every output at once.
        let mut by_input = vec![0.0f64; inp * out];
        for o in 0..out {
            for k in 0..inp {
                by_input[k * out + o] = f64::from(w[o * inp + k]);
            }
        }
        // The rows in order: each state's `from` share, then its `to`.
        let mut from_row = vec![NO_ROW; n];
        let mut to_row = vec![NO_ROW; n];
        let mut jobs: Vec<(usize, u8)> = Vec::with_capacity(2 * n);
        for i in 0..n {
            let want = sides.get(i).copied().unwrap_or(AS_FROM | AS_TO);
            for (bit, rows) in [(AS_FROM, &mut from_row), (AS_TO, &mut to_row)] {
                if want & bit != 0 {
                    rows[i] = jobs.len() as u32;
                    jobs.push((i, bit));
                }
            }
        }
        // Uninitialised: the chunks below write every own row, and a row of
        // the room is read only once `set_sources` has written it.
        let table = Tensor::empty(
            [(jobs.len() + room) as i64, out as i64],
            (Kind::Float, Device::Cpu),
        );
        let threads = usize::try_from(tch::get_num_threads()).unwrap_or(1).max(1);
        let mut buf = Vec::new();
        // A chunk at a time, so that the table is never held twice.
        for (c, chunk) in jobs.chunks(TABLE_CHUNK_ROWS).enumerate() {
            buf.clear();
            buf.resize(chunk.len() * out, 0.0f32);
            let fill = |jobs: &[(usize, u8)], rows: &mut [f32]| {
                let mut centred = vec![0.0f64; half];
                for (&(i, bit), row) in jobs.iter().zip(rows.chunks_exact_mut(out)) {
                    self.share(
                        &by_input,
                        &states[i * half..][..half],
                        bit,
                        &mut centred,
                        row,
                    );
                }
            };
            let threads = threads.min((chunk.len() / SHARES_PER_THREAD).max(1));
            if threads == 1 {
                fill(chunk, &mut buf);
            } else {
                let per_thread = chunk.len().div_ceil(threads);
                std::thread::scope(|scope| {
                    for (jobs, rows) in chunk
                        .chunks(per_thread)
                        .zip(buf.chunks_mut(per_thread * out))
                    {
                        scope.spawn(move || fill(jobs, rows));
                    }
                });
            }
            table
                .narrow(0, (c * TABLE_CHUNK_ROWS) as i64, chunk.len() as i64)
                .f_copy_(&Tensor::from_slice(&buf).view([chunk.len() as i64, out as i64]))
                .map_err(|e| e.to_string())?;
        }
        Ok(FirstLayer {
            table,
            out,
            rows: jobs.len(),
            from_row,
            to_row,
        })
    }

    /// One state's share `x` as the `from` ([`AS_FROM`]) or the `to` of a
    /// pair into `row`: each output's sum, the bias (as `from`), then the
    /// inputs in order, in `f64`; a block of outputs at a time stays in
    /// registers. `by_input`: the first layer's weights as `[in, out]`.
    fn share(&self, by_input: &[f64], x: &[f32], bit: u8, centred: &mut [f64], row: &mut [f32]) {
        let (_, b, [out, _]) = &self.layers[0];
        let out = *out;
        let offset = if bit == AS_FROM { 0 } else { x.len() };
        for (c, (&v, &m)) in centred
            .iter_mut()
            .zip(x.iter().zip(&self.in_mean[offset..]))
        {
            *c = f64::from(v) - f64::from(m);
        }
        let mut o0 = 0;
        while o0 < out {
            let lanes = (out - o0).min(SHARE_LANES);
            let mut acc = [0.0f64; SHARE_LANES];
            if bit == AS_FROM {
                for (a, &b) in acc.iter_mut().zip(&b[o0..o0 + lanes]) {
                    *a = f64::from(b);
                }
            }
            for (k, &v) in centred.iter().enumerate() {
                let col = &by_input[(offset + k) * out + o0..][..lanes];
                match <&[f64; SHARE_LANES]>::try_from(col) {
                    // A whole block: fixed sizes, so it vectorises.
                    Ok(col) => {
                        for (a, &w) in acc.iter_mut().zip(col) {
                            *a += w * v;
                        }
                    }
                    Err(_) => {
                        for (a, &w) in acc.iter_mut().zip(col) {
                            *a += w * v;
                        }
                    }
                }
            }
            for (t, &a) in row[o0..o0 + lanes].iter_mut().zip(&acc) {
                *t = a as f32;
            }
            o0 += lanes;
        }
    }

    /// Runs `pairs` (a pair `(a, b)`: the `from` share of state `a` of
    /// `first` and the `to` share of its state `b`) in passes of
    /// `batch_rows`, as [`FoldedMlp::run`] runs the same pairs laid out as
    /// inputs (to float32 rounding); returns `pairs x n_out`. Each pair's
    /// first layer is its two shares' sum, then the ReLU. With `screen`,
    /// the hidden layers after the first run in bfloat16 (the first, on
    /// raw pixels, and the output layer stay in `f32`): about twice as
    /// fast on CPUs with bfloat16 dot products, to about three
    /// significant digits. For screening, not for weights.
    pub(crate) fn run_pairs(
        &self,
        first: &FirstLayer,
        pairs: &[(usize, usize)],
        batch_rows: usize,
        screen: bool,
    ) -> Result<Vec<f32>, String> {
        let (n_from, n_to) = (first.from_row.len(), first.to_row.len());
        if let Some(&(a, b)) = pairs.iter().find(|p| p.0 >= n_from || p.1 >= n_to) {
            return Err(format!("pair ({a}, {b}) of {n_from} and {n_to} states"));
        }
        if let Some(&(a, b)) = pairs
            .iter()
            .find(|&&(a, b)| first.from_row[a] == NO_ROW || first.to_row[b] == NO_ROW)
        {
            return Err(format!(
                "pair ({a}, {b}) needs a share that was not computed"
            ));
        }
        let batch = batch_rows.max(1).min(pairs.len().max(1));
        let layers = self.tensors(batch as i64, screen);
        let offsets = Tensor::arange_start_step(0, 2 * batch as i64, 2, (Kind::Int64, Device::Cpu));
        let mut out = Vec::with_capacity(pairs.len() * self.n_out());
        let mut index = Vec::with_capacity(2 * batch);
        for chunk in pairs.chunks(batch) {
            let rows = chunk.len() as i64;
            index.clear();
            index.extend(
                chunk
                    .iter()
                    .flat_map(|&(a, b)| [i64::from(first.from_row[a]), i64::from(first.to_row[b])]),
            );
            let h = tch::no_grad(|| {
                let (mut h, ..) = Tensor::embedding_bag::<Tensor>(
                    &first.table,
                    &Tensor::from_slice(&index),
                    &offsets.narrow(0, 0, rows),
                    false,
                    0,
                    false,
                    None,
                    false,
                );
                if self.layers.len() > 1 {
                    let _ = h.relu_();
                }
                h
            });
            if self.layers.len() == 1 {
                let h = h.narrow(1, 0, self.n_out() as i64).contiguous();
                out.extend(Vec::<f32>::try_from(&h.view([-1])).map_err(|e| e.to_string())?);
            } else {
                out.extend(self.forward_from(&layers, 1, h, rows)?);
            }
        }
        Ok(out)
    }

    /// Writes the file for the TorchScript model whose FNV-1a 64 is
    /// `model_checksum` (atomically).
    pub(crate) fn save(&self, path: &Path, model_checksum: u64) -> std::io::Result<()> {
        let body = FileBody {
            model_checksum,
            mlp: self.clone(),
        };
        let payload = bincode::serde::encode_to_vec(&body, bincode::config::standard())
            .map_err(std::io::Error::other)?;
        kspace_types::container::write_atomic(
            path,
            &kspace_types::container::encode(MAGIC, VERSION, &payload),
        )
    }

    /// Reads the file and checks that it is whole (its checksum), fits
    /// together and belongs to the model whose FNV-1a 64 is
    /// `model_checksum`.
    pub(crate) fn load(path: &Path, model_checksum: u64) -> Result<Self, String> {
        let bytes =
            kspace_types::input::read_bounded(path, kspace_types::input::limits::MODEL_BYTES)
                .map_err(|e| e.to_string())?;
        let payload =
            kspace_types::container::decode(&bytes, MAGIC, VERSION).map_err(|e| e.to_string())?;
        let body: FileBody = kspace_types::container::decode_bincode(payload)?;
        if body.model_checksum != model_checksum {
            return Err(format!(
                "it was folded from another model (checksum {:016x}, the model's {model_checksum:016x})",
                body.model_checksum
            ));
        }
        body.mlp.validate()?;
        Ok(body.mlp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f64], shape: &[i64]) -> Tensor {
        Tensor::from_slice(v).view(shape).to_kind(Kind::Float)
    }

    /// A two-input network with one hidden layer, folded, against the
    /// same arithmetic done step by step.
    #[test]
    fn folding_matches_the_network_it_came_from() {
        let (in_mean, in_std) = (t(&[10.0, -2.0], &[2]), t(&[4.0, 0.5], &[2]));
        let (w0, b0) = (
            t(&[1.0, -2.0, 0.5, 3.0, -1.0, 1.0], &[3, 2]),
            t(&[0.1, -0.2, 0.3], &[3]),
        );
        let bn = [
            t(&[1.5, 0.5, -1.0], &[3]),
            t(&[0.0, 0.2, 0.1], &[3]),
            t(&[0.3, -0.1, 0.2], &[3]),
            t(&[2.0, 0.5, 1.0], &[3]),
        ];
        let (w1, b1) = (
            t(&[1.0, 2.0, -1.0, 0.5, 0.0, 1.0], &[2, 3]),
            t(&[0.05, -0.05], &[2]),
        );
        let (out_mean, out_std) = (t(&[1.0, -1.0], &[2]), t(&[2.0, 0.1], &[2]));
        let x = t(&[12.0, -1.5, 6.0, -2.5, 10.0, -2.0], &[3, 2]);
        let eps = 1e-5;
        let z = ((&x - &in_mean) / &in_std).matmul(&w0.tr()) + &b0;
        let z = (z - &bn[2]) / (&bn[3] + eps).sqrt() * &bn[0] + &bn[1];
        let want = (z.relu().matmul(&w1.tr()) + &b1) * &out_std + &out_mean;
        let hidden = [(w0.shallow_clone(), b0.shallow_clone(), bn, eps)];
        let f = FoldedMlp::fold(&in_mean, &in_std, &hidden, (&w1, &b1), &out_mean, &out_std)
            .expect("folds");
        let flat = Vec::<f32>::try_from(x.view([-1])).expect("rows");
        let got = f.run(&flat, 2).expect("runs");
        let want = Vec::<f32>::try_from(want.view([-1])).expect("rows");
        assert_eq!(got.len(), 6);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }

        // Pairs of states by index: the same outputs, in any passes. The
        // six one-value states give the three rows as pairs (0, 1), (2,
        // 3), (4, 5).
        let states = [12.0, -1.5, 6.0, -2.5, 10.0, -2.0];
        let first = f.first_layer(&states, &[]).expect("shares");
        for (pairs, batch, rows) in [
            (vec![(0, 1), (2, 3), (4, 5)], 2, vec![0, 1, 2]),
            (vec![(4, 5), (0, 1)], 1, vec![2, 0]),
        ] {
            let by_pairs = f
                .run_pairs(&first, &pairs, batch, false)
                .expect("runs pairs");
            let want: Vec<f32> = rows
                .iter()
                .flat_map(|&r| got[2 * r..2 * r + 2].to_vec())
                .collect();
            assert_eq!(by_pairs.len(), want.len());
            for (g, w) in by_pairs.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{by_pairs:?} against {want:?}");
            }
        }
        let err = f
            .run_pairs(&first, &[(0, 6)], 2, false)
            .expect_err("no state 6");
        assert!(err.contains("(0, 6) of 6 and 6 states"), "{err}");
        assert!(f.first_layer(&[], &[]).is_ok());
        // Only the shares asked for, and pairs that need another refused.
        let first = f
            .first_layer(&states, &[AS_FROM, AS_TO, AS_FROM, AS_TO, AS_FROM, AS_TO])
            .expect("shares");
        let by_pairs = f
            .run_pairs(&first, &[(4, 5), (0, 1)], 2, false)
            .expect("runs pairs");
        let every = f.first_layer(&states, &[]).expect("shares");
        let want = f
            .run_pairs(&every, &[(4, 5), (0, 1)], 2, false)
            .expect("runs pairs");
        assert_eq!(by_pairs, want, "the same values as with every share");
        let err = f
            .run_pairs(&first, &[(1, 0)], 2, false)
            .expect_err("no from share of state 1");
        assert!(err.contains("not computed"), "{err}");
        assert!(f.first_layer(&states, &[AS_FROM]).is_err());
        // A block's sources (states 4 and 0) in the room of a table of
        // every state's `to`: the same values as one table of both.
        let mut tos = f
            .first_layer_with_room(&states, &[AS_TO; 6], 2)
            .expect("shares");
        let sources = f
            .first_layer(&[10.0, 12.0], &[AS_FROM, AS_FROM])
            .expect("shares");
        tos.set_sources(&sources).expect("room for two");
        let by_two = f
            .run_pairs(&tos, &[(0, 5), (1, 1)], 2, false)
            .expect("runs pairs");
        assert_eq!(by_two, want, "the same values from sources in the room");
        let err = f
            .run_pairs(&tos, &[(2, 1)], 2, false)
            .expect_err("two sources");
        assert!(err.contains("(2, 1) of 2 and 6 states"), "{err}");
        // The next block's one source replaces them.
        let next = f.first_layer(&[6.0], &[AS_FROM]).expect("a share");
        tos.set_sources(&next).expect("room for one");
        let by_next = f.run_pairs(&tos, &[(0, 3)], 1, false).expect("runs");
        let want_next = f.run_pairs(&every, &[(2, 3)], 1, false).expect("runs");
        assert_eq!(by_next, want_next, "the next block's source");
        let three = f
            .first_layer(&[10.0, 12.0, 6.0], &[AS_FROM; 3])
            .expect("shares");
        assert!(tos.set_sources(&three).is_err(), "room for two only");
        assert!(tos.set_sources(&every).is_err(), "sources have no to");

        // Many shares, in two chunks, each on two threads: each share the
        // value it has computed alone.
        tch::set_num_threads(2);
        let many: Vec<f32> = (0..5_000).map(|i| (i as f32 * 0.37).sin() * 20.0).collect();
        let table = f.first_layer(&many, &[]).expect("shares");
        for i in [0, 1, 2_047, 2_048, 4_095, 4_096, 4_547, 4_548, 4_999] {
            let alone = f.first_layer(&many[i..=i], &[]).expect("shares");
            for (rows, row_alone) in [
                (&table.from_row, alone.from_row[0]),
                (&table.to_row, alone.to_row[0]),
            ] {
                let row = |t: &FirstLayer, r: u32| {
                    Vec::<f32>::try_from(t.table.get(i64::from(r))).expect("a row")
                };
                assert_eq!(row(&table, rows[i]), row(&alone, row_alone), "state {i}");
            }
        }

        // Saved and read back for the same model; refused for another.
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("m.folded.ot");
        f.save(&path, 0xdead_beef_0123_4567).expect("saves");
        assert_eq!(
            FoldedMlp::load(&path, 0xdead_beef_0123_4567).expect("loads"),
            f
        );
        let err = FoldedMlp::load(&path, 1).expect_err("another model");
        assert!(err.contains("another model"), "{err}");
        let mut bytes = std::fs::read(&path).expect("reads");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).expect("writes");
        let err = FoldedMlp::load(&path, 0xdead_beef_0123_4567).expect_err("damaged");
        assert!(err.contains("checksum"), "{err}");
        std::fs::write(&path, b"not a folded model").expect("writes");
        assert!(FoldedMlp::load(&path, 0xdead_beef_0123_4567).is_err());
    }
}
