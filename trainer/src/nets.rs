//! The actor and the twin critics of TD3-TDCTM (SPEC §5), with the dimension-spread input layer.
//!
//! Every network keeps all its parameters in one flat tensor, and each weight is a leaf aliasing a
//! slice of it (a detached view with its own `requires_grad`): the optimiser, the Polyak update
//! and checkpoints are then a handful of whole-tensor ops instead of a dozen per layer.
//!
//! The twin critics are fused: each layer of both critics is one batched matmul (`baddbmm`) over
//! a leading dimension of 2. Both training gradients, the critics' ([`TwinCritic::loss_and_gradient`])
//! and the actor's through Q1 ([`Actor::loss_and_gradient`]), are back-propagated by hand under
//! `no_grad`: the same products autograd would compute, but each weight's gradient is written
//! straight into its slice of one flat gradient (no per-leaf tensors to concatenate, no `.grad`
//! to zero), and input gradients are computed only where parameters lie behind them. The tests
//! check both against autograd on the leaves.
//!
//! The passes are shaped for MKL's single-threaded `sgemm` (each update thread runs one shard of
//! the minibatch, see [`crate::shards`]): layers with one or two output columns are computed
//! per critic or as the transposed product, which MKL runs several times faster; ReLU masks are
//! applied in place; gradients go into buffers reused from update to update ([`Grad`]).
//!
//! Initialisation matches PyTorch's `nn.Linear`: weights and biases uniform in
//! `[-1/sqrt(fan_in), 1/sqrt(fan_in)]`, drawn from the trainer's seeded generator.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// Shape of the network inputs implied by K and the trick switches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputLayout {
    /// K.
    pub k: usize,
    /// Trick 1: ζ is part of the state.
    pub information_enhancement: bool,
    /// Trick 3: the low-dimensional part passes a dense ReLU layer of 2K units first.
    pub dimension_spread: bool,
}

impl InputLayout {
    /// Length of the state the networks see: 2K + 3, or 2K + 2 without ζ.
    pub fn state_dim(&self) -> usize {
        2 * self.k + self.low_dim()
    }

    /// Length of the low-dimensional part `[x/D, y/D(, ζ')]`.
    pub fn low_dim(&self) -> usize {
        if self.information_enhancement { 3 } else { 2 }
    }

    /// Width of the first hidden layer's input: `[b, c]` plus the spread (2K) or the raw low part.
    pub fn feature_dim(&self) -> usize {
        if self.dimension_spread {
            4 * self.k
        } else {
            self.state_dim()
        }
    }

    /// Splits a batch of states `[B, state_dim]` into `[b, c]` and the low part.
    pub fn split(&self, s: &Tensor) -> (Tensor, Tensor) {
        let bc = s.narrow(1, 0, 2 * self.k as i64);
        let low = s.narrow(1, 2 * self.k as i64, self.low_dim() as i64);
        (bc, low)
    }
}

/// One named parameter: shape and PyTorch `nn.Linear` fan-in.
#[derive(Clone, Debug)]
struct ParamSpec {
    name: String,
    shape: Vec<i64>,
    fan_in: i64,
}

/// All parameters of one network in one flat tensor, with a leaf aliasing it per parameter.
#[derive(Debug)]
pub struct ParamSet {
    /// The storage of all parameters (no autograd: in-place updates go here).
    flat: Tensor,
    /// Leaves aliasing slices of `flat`, in spec order.
    views: Vec<Tensor>,
    /// Names, in spec order (checkpoint keys).
    names: Vec<String>,
}

impl ParamSet {
    fn new(specs: &[ParamSpec], rng: &mut ChaCha8Rng) -> Self {
        let mut values: Vec<f32> = Vec::new();
        for s in specs {
            let n: i64 = s.shape.iter().product();
            let bound = 1.0 / (s.fan_in as f64).sqrt();
            values.extend((0..n).map(|_| ((rng.random::<f64>() * 2.0 - 1.0) * bound) as f32));
        }
        Self::from_values(specs, &values)
    }

    fn from_values(specs: &[ParamSpec], values: &[f32]) -> Self {
        let flat = Tensor::from_slice(values);
        let mut views = Vec::with_capacity(specs.len());
        let mut off = 0i64;
        for s in specs {
            let n: i64 = s.shape.iter().product();
            let view = flat.narrow(0, off, n).view(s.shape.as_slice());
            views.push(view.detach().set_requires_grad(true));
            off += n;
        }
        Self {
            flat,
            views,
            names: specs.iter().map(|s| s.name.clone()).collect(),
        }
    }

    /// The flat storage (for the optimiser, Polyak updates and checkpoints).
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// Parameter count.
    pub fn numel(&self) -> i64 {
        self.flat.size()[0]
    }

    /// The parameter names, in storage order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Another handle on the same parameters (for a shard thread; updates stay visible).
    fn alias(&self) -> Self {
        Self {
            flat: self.flat.shallow_clone(),
            views: self.views.iter().map(Tensor::shallow_clone).collect(),
            names: self.names.clone(),
        }
    }

    /// A deep copy with its own storage (targets start as copies of their online networks).
    fn deep_clone(&self, specs: &[ParamSpec]) -> Self {
        Self::from_values(specs, &to_vec(&self.flat))
    }

    /// Overwrites the values (a checkpoint load); the shape must match.
    pub fn load(&mut self, values: &[f32]) -> Result<(), String> {
        if values.len() as i64 != self.numel() {
            return Err(format!(
                "expected {} values, got {}",
                self.numel(),
                values.len()
            ));
        }
        tch::no_grad(|| self.flat.copy_(&Tensor::from_slice(values)));
        Ok(())
    }

    /// An uninitialised gradient buffer shaped like the parameters (for hand-written backward
    /// passes, which write every entry).
    pub fn grad_buffer(&self) -> Grad {
        let flat = self.flat.empty_like();
        let mut off = 0i64;
        let views = self
            .views
            .iter()
            .map(|v| {
                let n = v.numel() as i64;
                off += n;
                flat.narrow(0, off - n, n).view(v.size().as_slice())
            })
            .collect();
        Grad { flat, views }
    }

    /// `d loss / d params` by autograd, flat in storage order (the tests' reference).
    #[cfg(test)]
    pub fn gradient(&self, loss: &Tensor) -> Tensor {
        let grads = Tensor::run_backward(&[loss], &self.views, false, false);
        let flat: Vec<Tensor> = grads.iter().map(|g| g.reshape(-1)).collect();
        Tensor::cat(&flat, 0)
    }
}

/// A flat gradient and views into it shaped like the parameters, reused from update to update.
#[derive(Debug)]
pub struct Grad {
    flat: Tensor,
    views: Vec<Tensor>,
}

impl Grad {
    /// The flat gradient (another handle on the buffer).
    pub fn flat(&self) -> Tensor {
        self.flat.shallow_clone()
    }
}

/// A tensor's values as a `Vec<f32>`.
pub fn to_vec(t: &Tensor) -> Vec<f32> {
    let t = t.detach().to_kind(Kind::Float).contiguous().view(-1);
    let n = t.size()[0] as usize;
    let mut out = vec![0.0f32; n];
    t.copy_data(&mut out, n);
    out
}

fn spec(name: &str, shape: &[i64], fan_in: i64) -> ParamSpec {
    ParamSpec {
        name: name.to_owned(),
        shape: shape.to_vec(),
        fan_in,
    }
}

/// `relu(low·Ws + bs)` concatenated after `[b, c]` (trick 3), or the raw state.
fn features(layout: &InputLayout, s: &Tensor, spread: Option<(&Tensor, &Tensor)>) -> Tensor {
    match spread {
        Some((w, b)) => {
            let (bc, low) = layout.split(s);
            Tensor::cat(&[bc, b.addmm(&low, w).relu_()], 1)
        }
        None => s.shallow_clone(),
    }
}

/// The deterministic policy π(s): two ReLU hidden layers and a tanh output of 2 values.
#[derive(Debug)]
pub struct Actor {
    /// Input layout.
    pub layout: InputLayout,
    /// Parameters: [spread.w, spread.b,] l1.w, l1.b, l2.w, l2.b, out.w, out.b; weights `[in, out]`.
    pub params: ParamSet,
    specs: Vec<ParamSpec>,
}

impl Actor {
    /// A freshly initialised actor with `hidden` units per hidden layer.
    pub fn new(layout: InputLayout, hidden: i64, rng: &mut ChaCha8Rng) -> Self {
        let specs = Self::specs(&layout, hidden);
        let params = ParamSet::new(&specs, rng);
        Self {
            layout,
            params,
            specs,
        }
    }

    fn specs(layout: &InputLayout, hidden: i64) -> Vec<ParamSpec> {
        let mut v = Vec::new();
        let f = layout.feature_dim() as i64;
        if layout.dimension_spread {
            let (lo, k2) = (layout.low_dim() as i64, 2 * layout.k as i64);
            v.push(spec("spread.w", &[lo, k2], lo));
            v.push(spec("spread.b", &[k2], lo));
        }
        v.push(spec("l1.w", &[f, hidden], f));
        v.push(spec("l1.b", &[hidden], f));
        v.push(spec("l2.w", &[hidden, hidden], hidden));
        v.push(spec("l2.b", &[hidden], hidden));
        v.push(spec("out.w", &[hidden, 2], hidden));
        v.push(spec("out.b", &[2], hidden));
        v
    }

    /// A copy with its own storage.
    pub fn deep_clone(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.deep_clone(&self.specs),
            specs: self.specs.clone(),
        }
    }

    /// Another handle on the same parameters: in-place updates of either are seen by both.
    pub fn alias(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.alias(),
            specs: self.specs.clone(),
        }
    }

    /// π(s) in `[-1, 1]²` for states `[B, state_dim]`.
    pub fn forward(&self, s: &Tensor) -> Tensor {
        let p = &self.params.views;
        let (spread, rest) = if self.layout.dimension_spread {
            (Some((&p[0], &p[1])), &p[2..])
        } else {
            (None, &p[..])
        };
        let x = features(&self.layout, s, spread);
        let h = rest[1].addmm(&x, &rest[0]).relu_();
        let h = rest[3].addmm(&h, &rest[2]).relu_();
        two_column_dense(&h, &rest[4], &rest[5]).tanh_()
    }

    /// The actor loss `−mean Q1(s, π(s))` and its flat gradient, for states `[B, state_dim]`, the
    /// mean taken over a minibatch of `batch` rows (`B` for a whole minibatch; a shard's loss
    /// and gradient are its part of the minibatch's).
    /// Q1's weights are constants here (the actor update must not train the critic), so the
    /// backward pass, written out like [`TwinCritic::loss_and_gradient`]'s, carries through Q1
    /// only the input gradient of the action, which enters Q1's first layer through its own two
    /// rows of `l1.w`.
    pub fn loss_and_gradient(
        &self,
        critic: &TwinCritic,
        s: &Tensor,
        batch: i64,
    ) -> (Tensor, Tensor) {
        let grad = self.params.grad_buffer();
        let loss = self.loss_and_gradient_into(critic, s, batch, &grad);
        (loss, grad.flat)
    }

    /// [`loss_and_gradient`](Self::loss_and_gradient), writing the gradient into `grad` (from
    /// this actor's [`ParamSet::grad_buffer`]) and returning the loss.
    pub fn loss_and_gradient_into(
        &self,
        critic: &TwinCritic,
        s: &Tensor,
        batch: i64,
        grad: &Grad,
    ) -> Tensor {
        tch::no_grad(|| {
            let layout = &self.layout;
            let p = &self.params.views;
            let gv = &grad.views;
            let k2 = 2 * layout.k as i64;
            let f = layout.feature_dim() as i64;
            // π(s), keeping the activations.
            let (spread, p, g) = if layout.dimension_spread {
                let (bc, low) = layout.split(s);
                let sp = p[1].addmm(&low, &p[0]).relu_();
                let x = Tensor::cat(&[bc, sp.shallow_clone()], 1);
                (Some((low, sp, x)), &p[2..], &gv[2..])
            } else {
                (None, &p[..], &gv[..])
            };
            let x = spread.as_ref().map_or(s, |(_, _, x)| x);
            let h1 = p[1].addmm(x, &p[0]).relu_();
            let h2 = p[3].addmm(&h1, &p[2]).relu_();
            let a = two_column_dense(&h2, &p[4], &p[5]).tanh_();
            // Q1(s, a): the state's part of the first layer, then the action's rows.
            let (c_spread, c) = critic.split();
            let cx = match c_spread {
                Some((w, b)) => {
                    let (bc, low) = layout.split(s);
                    Tensor::cat(&[bc, b.get(0).addmm(&low, &w.get(0)).relu_()], 1)
                }
                None => s.shallow_clone(),
            };
            let (cw1, cw2, cw3) = (c[0].get(0), c[2].get(0), c[4].get(0));
            let cw1_a = cw1.narrow(0, f, 2);
            let ch1 = c[1]
                .get(0)
                .addmm(&cx, &cw1.narrow(0, 0, f))
                .addmm_(&a, &cw1_a)
                .relu_();
            let ch2 = c[3].get(0).addmm(&ch1, &cw2).relu_();
            let q = c[5].get(0).addmm(&ch2, &cw3);
            let loss = q.sum(Kind::Float) * (-1.0 / batch as f64);
            // Back through Q1 to the action, then through π. d loss / d Q1 is the same −1/batch
            // on every row, so its product with the output weights is one broadcast row.
            let dq_w = cw3.tr() * (-1.0 / batch as f64);
            let dch2 = ch2.threshold_backward(&dq_w.expand(ch2.size().as_slice(), false), 0.0);
            let dch1 = in_place_relu_backward(dch2.mm(&cw2.tr()), &ch1);
            // dch1·cw1_aᵀ as (cw1_a·dch1ᵀ)ᵀ: see `two_column_dense`.
            let da = Tensor::tanh_backward(&cw1_a.mm(&dch1.tr()).tr(), &a);
            // π's output layer, transposed likewise: d w = (daᵀ·h2)ᵀ.
            g[4].shallow_clone().copy_(&da.tr().mm(&h2).tr());
            let _ = da.sum_intlist_out(&g[5], [0i64].as_slice(), false, Kind::Float);
            let dh2 = in_place_relu_backward(da.mm(&p[4].tr()), &h2);
            let dh1 = in_place_relu_backward(dense_backward(&h1, &dh2, &p[2], (&g[2], &g[3])), &h1);
            dense_grad(x, &dh1, (&g[0], &g[1]));
            if let Some((low, sp, _)) = &spread {
                let w = p[0].narrow(0, k2, k2).tr().contiguous();
                let dsp = in_place_relu_backward(dh1.mm(&w), sp);
                dense_grad(low, &dsp, (&gv[0], &gv[1]));
            }
            loss
        })
    }
}

/// Both critics Q1, Q2 fused: every layer is one batched matmul over a leading dimension of 2.
#[derive(Debug)]
pub struct TwinCritic {
    /// Input layout.
    pub layout: InputLayout,
    /// Parameters: [spread.w [2,lo,2K], spread.b [2,1,2K],] l1.w [2,F+2,H], l1.b [2,1,H],
    /// l2.w [2,H,H], l2.b [2,1,H], out.w [2,H,1], out.b [2,1,1].
    pub params: ParamSet,
    specs: Vec<ParamSpec>,
}

impl TwinCritic {
    /// Two freshly initialised critics (Q1 drawn first, then Q2, layer by layer).
    pub fn new(layout: InputLayout, hidden: i64, rng: &mut ChaCha8Rng) -> Self {
        let specs = Self::specs(&layout, hidden);
        let params = ParamSet::new(&specs, rng);
        Self {
            layout,
            params,
            specs,
        }
    }

    fn specs(layout: &InputLayout, hidden: i64) -> Vec<ParamSpec> {
        let mut v = Vec::new();
        let f = layout.feature_dim() as i64 + 2;
        if layout.dimension_spread {
            let (lo, k2) = (layout.low_dim() as i64, 2 * layout.k as i64);
            v.push(spec("spread.w", &[2, lo, k2], lo));
            v.push(spec("spread.b", &[2, 1, k2], lo));
        }
        v.push(spec("l1.w", &[2, f, hidden], f));
        v.push(spec("l1.b", &[2, 1, hidden], f));
        v.push(spec("l2.w", &[2, hidden, hidden], hidden));
        v.push(spec("l2.b", &[2, 1, hidden], hidden));
        v.push(spec("out.w", &[2, hidden, 1], hidden));
        v.push(spec("out.b", &[2, 1, 1], hidden));
        v
    }

    /// A copy with its own storage.
    pub fn deep_clone(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.deep_clone(&self.specs),
            specs: self.specs.clone(),
        }
    }

    /// Another handle on the same parameters: in-place updates of either are seen by both.
    pub fn alias(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.alias(),
            specs: self.specs.clone(),
        }
    }

    fn split(&self) -> (Option<(&Tensor, &Tensor)>, &[Tensor]) {
        let p = &self.params.views;
        if self.layout.dimension_spread {
            (Some((&p[0], &p[1])), &p[2..])
        } else {
            (None, &p[..])
        }
    }

    /// `[Q1, Q2]` as `[2, B, 1]` for states `[B, state_dim]` and actions `[B, 2]`.
    pub fn forward(&self, s: &Tensor, a: &Tensor) -> Tensor {
        self.layers(s, a).q
    }

    /// The forward pass, keeping what the hand-written backward needs.
    fn layers(&self, s: &Tensor, a: &Tensor) -> Activations {
        let (spread, p) = self.split();
        let b = s.size()[0];
        let (spread, x) = match spread {
            Some((w, bias)) => {
                let (bc, low) = self.layout.split(s);
                let lo = low
                    .unsqueeze(0)
                    .expand([2, b, self.layout.low_dim() as i64], false);
                let sp = bias.baddbmm(&lo, w, 1.0, 1.0).relu_();
                let fixed = Tensor::cat(&[bc, a.shallow_clone()], 1).unsqueeze(0);
                let fixed = fixed.expand([2, b, 2 * self.layout.k as i64 + 2], false);
                // [b, c, spread, a]: the same order as the actor's features plus the action.
                let (bc2, a2) = (
                    fixed.narrow(2, 0, 2 * self.layout.k as i64),
                    fixed.narrow(2, 2 * self.layout.k as i64, 2),
                );
                let x = Tensor::cat(&[bc2, sp.shallow_clone(), a2], 2);
                (Some((lo, sp)), x)
            }
            None => {
                let x = Tensor::cat(&[s.shallow_clone(), a.shallow_clone()], 1).unsqueeze(0);
                let x = x.expand([2, b, self.layout.state_dim() as i64 + 2], false);
                (None, x)
            }
        };
        let h1 = p[1].baddbmm(&x, &p[0], 1.0, 1.0).relu_();
        let h2 = p[3].baddbmm(&h1, &p[2], 1.0, 1.0).relu_();
        // One output column: MKL's batched product is slow there, two plain ones are not.
        let q = Tensor::stack(
            &[0, 1].map(|i: i64| p[5].get(i).addmm(&h2.get(i), &p[4].get(i))),
            0,
        );
        Activations {
            spread,
            x,
            h1,
            h2,
            q,
        }
    }

    /// The critic loss `2·mean((Q − y)²)` over both critics `Q = [Q1, Q2]` (each critic's mean
    /// squared TD error, summed) and its flat gradient, for targets `y` `[B, 1]`, the mean taken
    /// over a minibatch of `batch` rows (`B` for a whole minibatch; a shard's loss and gradient
    /// are its part of the minibatch's).
    ///
    /// The backward pass is written out rather than taped: it computes the same products autograd
    /// would, but writes each weight's gradient straight into its slice of the flat gradient
    /// (no per-leaf tensors to concatenate), and propagates into the first layer's input only
    /// through the spread columns, the sole part of it with parameters behind it.
    pub fn loss_and_gradient(
        &self,
        s: &Tensor,
        a: &Tensor,
        y: &Tensor,
        batch: i64,
    ) -> (Tensor, Tensor) {
        let grad = self.params.grad_buffer();
        let loss = self.loss_and_gradient_into(s, a, y, batch, &grad);
        (loss, grad.flat)
    }

    /// [`loss_and_gradient`](Self::loss_and_gradient), writing the gradient into `grad` (from
    /// these critics' [`ParamSet::grad_buffer`]) and returning the loss.
    pub fn loss_and_gradient_into(
        &self,
        s: &Tensor,
        a: &Tensor,
        y: &Tensor,
        batch: i64,
        grad: &Grad,
    ) -> Tensor {
        tch::no_grad(|| {
            let act = self.layers(s, a);
            let diff = &act.q - y.unsqueeze(0);
            let loss = diff.square().sum(Kind::Float) * (1.0 / batch as f64);
            let g = &grad.views;
            let (spread, p) = self.split();
            let (g_spread, g) = if spread.is_some() {
                (Some((&g[0], &g[1])), &g[2..])
            } else {
                (None, &g[..])
            };
            let t = |x: &Tensor| x.transpose(1, 2);
            // d loss / d Q = 2·2(Q − y)/(2B).
            let dq = diff * (2.0 / batch as f64);
            // The output layer (one column): d w = (dqᵀ·h2)ᵀ, stored alike as [2, H, 1] and
            // [2, 1, H]; d h2 = dq·wᵀ, an outer product, as a broadcast.
            let h = act.h2.size()[2];
            let _ = t(&dq).bmm_out(&g[4].view([2, 1, h]), &act.h2);
            let _ = dq.sum_intlist_out(&g[5], [1i64].as_slice(), true, Kind::Float);
            let dh2 = in_place_relu_backward(&dq * t(&p[4]), &act.h2);
            let dh1 = twin_dense_backward(&act.h1, &dh2, &p[2], (&g[2], &g[3]));
            let dh1 = in_place_relu_backward(dh1, &act.h1);
            twin_dense_grad(&act.x, &dh1, (&g[0], &g[1]));
            if let (Some((lo, sp)), Some((gw, gb))) = (&act.spread, g_spread) {
                let k2 = 2 * self.layout.k as i64;
                let w = t(&p[0].narrow(1, k2, k2)).contiguous();
                let dsp = in_place_relu_backward(dh1.bmm(&w), sp);
                twin_dense_grad(lo, &dsp, (gw, gb));
            }
            loss
        })
    }
}

/// What [`TwinCritic::layers`] keeps for the backward pass; every tensor `[2, B, ·]`.
struct Activations {
    /// The low part (broadcast over both critics) and each critic's spread output.
    spread: Option<(Tensor, Tensor)>,
    /// The first layer's input.
    x: Tensor,
    /// The hidden layers' outputs (after ReLU).
    h1: Tensor,
    h2: Tensor,
    /// `[Q1, Q2]`.
    q: Tensor,
}

/// Writes the gradients of a dense layer `out = b + x·w` into `gw`, `gb`, given
/// `dout = d loss / d out`: `xᵀ·dout` and the batch sum of `dout`.
fn dense_grad(x: &Tensor, dout: &Tensor, (gw, gb): (&Tensor, &Tensor)) {
    let _ = x.tr().mm_out(gw, dout);
    let _ = dout.sum_intlist_out(gb, [0i64].as_slice(), gb.dim() == 2, Kind::Float);
}

/// [`dense_grad`], returning `d loss / d x = dout·wᵀ` as well.
fn dense_backward(x: &Tensor, dout: &Tensor, w: &Tensor, g: (&Tensor, &Tensor)) -> Tensor {
    dense_grad(x, dout, g);
    dout.mm(&w.tr())
}

/// [`dense_grad`] for both critics at once (`[2, ·, ·]` tensors).
fn twin_dense_grad(x: &Tensor, dout: &Tensor, (gw, gb): (&Tensor, &Tensor)) {
    let _ = x.transpose(1, 2).bmm_out(gw, dout);
    let _ = dout.sum_intlist_out(gb, [1i64].as_slice(), true, Kind::Float);
}

/// `relu'(out) ⊙ grad` for a ReLU output `out`, in `grad`'s memory.
fn in_place_relu_backward(grad: Tensor, out: &Tensor) -> Tensor {
    let _ = out.threshold_backward_grad_input(&grad, &grad, 0.0);
    grad
}

/// `b + h·w` for an output layer of two columns (`w` `[H, 2]`), as the transposed view of
/// `b + wᵀ·hᵀ`: MKL's product with two output columns is about four times slower than the
/// same product with two output rows.
fn two_column_dense(h: &Tensor, w: &Tensor, b: &Tensor) -> Tensor {
    b.view([-1, 1]).addmm(&w.tr().contiguous(), &h.tr()).tr()
}

/// [`twin_dense_grad`], returning `d loss / d x = dout·wᵀ` as well.
fn twin_dense_backward(x: &Tensor, dout: &Tensor, w: &Tensor, g: (&Tensor, &Tensor)) -> Tensor {
    twin_dense_grad(x, dout, g);
    dout.bmm(&w.transpose(1, 2))
}

/// Multiply-adds of one forward pass of the actor and of one critic at batch `b` (for GFLOP/s).
pub fn forward_macs(layout: &InputLayout, hidden: i64, b: i64) -> (i64, i64) {
    let f = layout.feature_dim() as i64;
    let spread = if layout.dimension_spread {
        layout.low_dim() as i64 * 2 * layout.k as i64
    } else {
        0
    };
    let actor = b * (spread + f * hidden + hidden * hidden + hidden * 2);
    let critic = b * (spread + (f + 2) * hidden + hidden * hidden + hidden);
    (actor, critic)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn layout() -> InputLayout {
        InputLayout {
            k: 4,
            information_enhancement: true,
            dimension_spread: true,
        }
    }

    #[test]
    fn init_is_bounded_like_pytorch_linear() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let a = Actor::new(layout(), 32, &mut rng);
        let w = to_vec(&a.params.views[2]); // l1.w, fan_in = 4K = 16
        let bound = 1.0 / 16f32.sqrt();
        assert!(w.iter().all(|v| v.abs() <= bound));
        let max = w.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(max > 0.9 * bound, "{max}");
    }

    #[test]
    fn fused_critics_differ_and_the_actor_loss_uses_q1() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let actor = Actor::new(layout(), 16, &mut rng);
        let c = TwinCritic::new(layout(), 16, &mut rng);
        let s = Tensor::rand([5, 11], (Kind::Float, tch::Device::Cpu));
        let a = Tensor::rand([5, 2], (Kind::Float, tch::Device::Cpu));
        let q = c.forward(&s, &a);
        assert_eq!(q.size(), [2, 5, 1]);
        assert!((q.get(0) - q.get(1)).abs().max().double_value(&[]) > 1e-4);
        let (loss, _) = actor.loss_and_gradient(&c, &s, 5);
        let want = -c.forward(&s, &actor.forward(&s)).get(0).mean(Kind::Float);
        let diff = (loss - want).abs().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
    }

    /// `|got − want| ≤ 1e-5 · max |want|`.
    fn assert_close(got: &Tensor, want: &Tensor) {
        let err = (got - want).abs().max().double_value(&[]);
        let scale = want.abs().max().double_value(&[]);
        assert!(err <= 1e-5 * scale, "{err} vs {scale}");
    }

    #[test]
    fn the_hand_written_actor_gradient_equals_autograd() {
        for dimension_spread in [true, false] {
            let layout = InputLayout {
                dimension_spread,
                ..layout()
            };
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let actor = Actor::new(layout, 16, &mut rng);
            let c = TwinCritic::new(layout, 16, &mut rng);
            let s = Tensor::rand([6, 11], (Kind::Float, tch::Device::Cpu)) - 0.5;
            let (_, grad) = actor.loss_and_gradient(&c, &s, 6);
            let taped = -c.forward(&s, &actor.forward(&s)).get(0).mean(Kind::Float);
            assert_close(&grad, &actor.params.gradient(&taped));
        }
    }

    #[test]
    fn the_hand_written_critic_gradient_equals_autograd() {
        for dimension_spread in [true, false] {
            let layout = InputLayout {
                dimension_spread,
                ..layout()
            };
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let c = TwinCritic::new(layout, 16, &mut rng);
            let s = Tensor::rand([6, 11], (Kind::Float, tch::Device::Cpu)) - 0.5;
            let a = Tensor::rand([6, 2], (Kind::Float, tch::Device::Cpu)) - 0.5;
            let y = Tensor::rand([6, 1], (Kind::Float, tch::Device::Cpu));
            let (loss, grad) = c.loss_and_gradient(&s, &a, &y, 6);
            let taped = (c.forward(&s, &a) - y.unsqueeze(0))
                .square()
                .mean(Kind::Float)
                * 2.0;
            assert!((loss.double_value(&[]) - taped.double_value(&[])).abs() < 1e-6);
            assert_close(&grad, &c.params.gradient(&taped));
        }
    }

    #[test]
    fn shard_gradients_sum_to_the_minibatch_gradient() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let actor = Actor::new(layout(), 16, &mut rng);
        let c = TwinCritic::new(layout(), 16, &mut rng);
        let cpu = (Kind::Float, tch::Device::Cpu);
        let s = Tensor::rand([7, 11], cpu) - 0.5;
        let a = Tensor::rand([7, 2], cpu) - 0.5;
        let y = Tensor::rand([7, 1], cpu);
        let rows = |t: &Tensor, lo: i64, n: i64| t.narrow(0, lo, n);
        let (loss, grad) = c.loss_and_gradient(&s, &a, &y, 7);
        let parts: Vec<_> = [(0, 3), (3, 4)]
            .iter()
            .map(|&(lo, n)| {
                c.loss_and_gradient(&rows(&s, lo, n), &rows(&a, lo, n), &rows(&y, lo, n), 7)
            })
            .collect();
        assert_close(&(&parts[0].1 + &parts[1].1), &grad);
        assert_close(&(&parts[0].0 + &parts[1].0), &loss);
        let (loss, grad) = actor.loss_and_gradient(&c, &s, 7);
        let parts: Vec<_> = [(0, 3), (3, 4)]
            .iter()
            .map(|&(lo, n)| actor.loss_and_gradient(&c, &rows(&s, lo, n), 7))
            .collect();
        assert_close(&(&parts[0].1 + &parts[1].1), &grad);
        assert_close(&(&parts[0].0 + &parts[1].0), &loss);
    }

    #[test]
    fn gradients_reach_the_flat_storage() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let actor = Actor::new(layout(), 8, &mut rng);
        let s = Tensor::rand([3, 11], (Kind::Float, tch::Device::Cpu));
        let mut grads = Vec::new();
        for _ in 0..2 {
            let out = actor.forward(&s);
            let g = to_vec(&actor.params.gradient(&out.sum(Kind::Float)));
            assert_eq!(g.len() as i64, actor.params.numel());
            // d Σout / d out.b[j] = Σ_batch (1 − tanh²), the last two entries of the flat gradient.
            let o = to_vec(&out);
            for j in 0..2 {
                let want: f32 = o.chunks(2).map(|r| 1.0 - r[j] * r[j]).sum();
                let got = g[g.len() - 2 + j];
                assert!((got - want).abs() < 1e-5, "{got} vs {want}");
            }
            grads.push(g);
        }
        // Nothing accumulates: the second gradient equals the first, not twice it.
        assert_eq!(grads[0], grads[1]);
        // A changed flat tensor changes the output: the leaves share its storage.
        let before = to_vec(&actor.forward(&s));
        let _ = actor.params.flat().shallow_clone().g_add_scalar_(0.1);
        assert_ne!(before, to_vec(&actor.forward(&s)));
    }
}
