//! The actor and the twin critics of TD3-TDCTM (MODEL §5), with the dimension-spread input layer.
//!
//! The fused backend's storage of the actor and the twin critics of TD3-TDCTM (MODEL §5), with the
//! dimension-spread input layer: what each network's parameters are called, their shapes, their
//! initial values, and one flat tensor per network that holds them (the optimiser, the Polyak
//! update and checkpoints are then a handful of whole-tensor ops instead of a dozen per layer).
//! No handle to that storage leaves the crate: the update's passes borrow it as slices
//! ([`crate::kernels::with_memory`]), which is sound only while nothing else can reach it.
//!
//! The twin critics are stored fused: per parameter Q1's block, then Q2's (`[2, …]`). Training,
//! acting and evaluation run these networks through [`crate::passes`]; what the networks
//! compute is defined once, by the reference backend ([`crate::reference`]), which the passes'
//! tests hold them to (values and, through autograd, gradients).
//!
//! Initialisation matches PyTorch's `nn.Linear`: weights and biases uniform in
//! `[-1/sqrt(fan_in), 1/sqrt(fan_in)]`, drawn from the trainer's seeded generator.

use rand::RngExt;
use rand_distr::Distribution;

use crate::aligned::Aligned;
use crate::config::{FleetLearner, Tricks};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// What the environment's observations and actions hold: K nodes and M UAVs, each with a
/// position and, with altitude control, an altitude (MODEL §4, §8). A bare K is the paper's
/// model: one UAV at a fixed altitude.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// K.
    pub k: usize,
    /// M, UAVs per lane.
    pub uavs: usize,
    /// Each UAV's altitude is observed and chosen.
    pub altitude: bool,
}

impl From<usize> for Shape {
    fn from(k: usize) -> Self {
        Self {
            k,
            uavs: 1,
            altitude: false,
        }
    }
}

impl Shape {
    /// Values per UAV in the observation and in the action: 2, or 3 with altitude.
    pub fn per_uav(&self) -> usize {
        2 + usize::from(self.altitude)
    }

    /// Action components: `[θ, v(, h)]` per UAV.
    pub fn action_dim(&self) -> usize {
        self.uavs * self.per_uav()
    }

    /// The server's observation length: `[b, c]`, the UAVs, ζ.
    pub fn obs_dim(&self) -> usize {
        2 * self.k + self.uavs * self.per_uav() + 1
    }
}

/// Shape of the network inputs implied by the environment's [`Shape`] and the trick switches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputLayout {
    /// K.
    pub k: usize,
    /// M, UAVs per lane.
    pub uavs: usize,
    /// Each UAV's altitude is observed and chosen.
    pub altitude: bool,
    /// Trick 1: ζ is part of the state.
    pub information_enhancement: bool,
    /// Trick 3: the low-dimensional part passes a dense ReLU layer of 2K units first.
    pub dimension_spread: bool,
    /// The actor is shared by the fleet's UAVs (`td3.fleet = "shared"`): it reads one UAV's own
    /// view ([`own_views`]) and outputs that UAV's action; the critics still see the whole
    /// (own-first) state and joint action.
    pub shared_actor: bool,
    /// Columns of the actor's Fourier-feature matrix (`td3.fourier`; 0: none): the actor's
    /// first layer reads `2·fourier` more inputs. The critics' inputs are as without it.
    pub fourier: usize,
}

impl InputLayout {
    /// The layout for `shape` with the tricks' switches.
    pub fn new(shape: Shape, information_enhancement: bool, dimension_spread: bool) -> Self {
        Self {
            k: shape.k,
            uavs: shape.uavs,
            altitude: shape.altitude,
            information_enhancement,
            dimension_spread,
            shared_actor: false,
            fourier: 0,
        }
    }

    /// The layout a learner gives its networks for `shape`: the tricks' input switches, and the
    /// actor shared by the fleet's UAVs when `fleet` asks for it and there is a fleet (with one
    /// UAV every learner is the paper's).
    pub fn of_learner(shape: Shape, tricks: Tricks, fleet: FleetLearner) -> Self {
        Self {
            shared_actor: fleet == FleetLearner::Shared && shape.uavs > 1,
            ..Self::new(
                shape,
                tricks.information_enhancement,
                tricks.dimension_spread,
            )
        }
    }

    /// The actor's outputs: the joint action, or one UAV's with a shared actor.
    pub fn actor_outputs(&self) -> usize {
        if self.shared_actor {
            self.shape().per_uav()
        } else {
            self.action_dim()
        }
    }

    /// The environment's shape.
    pub fn shape(&self) -> Shape {
        Shape {
            k: self.k,
            uavs: self.uavs,
            altitude: self.altitude,
        }
    }

    /// Action components: 2 in the paper's model.
    pub fn action_dim(&self) -> usize {
        self.shape().action_dim()
    }

    /// Length of the state the networks see: 2K + 3 in the paper's model, or 2K + 2 without ζ.
    pub fn state_dim(&self) -> usize {
        2 * self.k + self.low_dim()
    }

    /// Length of the low-dimensional part `[x/D, y/D(, ζ')]` (every UAV's position, and its
    /// altitude with altitude control, then ζ).
    pub fn low_dim(&self) -> usize {
        self.uavs * self.shape().per_uav() + usize::from(self.information_enhancement)
    }

    /// Width of the first hidden layer's input: `[b, c]` plus the spread (2K) or the raw low part.
    pub fn feature_dim(&self) -> usize {
        if self.dimension_spread {
            4 * self.k
        } else {
            self.state_dim()
        }
    }

    /// Width of the actor's first hidden layer's input: [`Self::feature_dim`], then the Fourier
    /// features' sines and cosines.
    pub fn actor_feature_dim(&self) -> usize {
        self.feature_dim() + 2 * self.fourier
    }

    /// The position values the Fourier features read: every UAV's `[x/D, y/D(, h/h_max)]`, the
    /// low part's first values.
    pub fn position_dim(&self) -> usize {
        self.uavs * self.shape().per_uav()
    }

    /// Splits a batch of states `[B, state_dim]` into `[b, c]` and the low part.
    pub fn split(&self, s: &Tensor) -> (Tensor, Tensor) {
        let bc = s.narrow(1, 0, 2 * self.k as i64);
        let low = s.narrow(1, 2 * self.k as i64, self.low_dim() as i64);
        (bc, low)
    }
}

/// Every UAV's own view of `n` observations (row-major, each [`Shape::obs_dim`] long): for lane
/// row `l` and UAV `m`, row `l·M + m` of the result is the observation with the UAVs' positions
/// rotated so that UAV m's comes first, then m + 1's, … (mod M): `[b, c, p_m, p_{m+1}, …,
/// p_{m−1}, ζ]`. The rotation holds for views too: UAV r of m's view sees m's view rotated by r,
/// which is what lets a critic's target compute every UAV's next action from one UAV's stored
/// view. A shared actor acting on these rows gives the joint actions in the fleet's order, row
/// by row. With one UAV each view is the observation.
pub fn own_views(shape: Shape, obs: &[f32], n: usize) -> Vec<f32> {
    let (dim, m) = (shape.obs_dim(), shape.uavs);
    let columns: Vec<Vec<usize>> = (0..m).map(|r| view_columns(shape, dim, r)).collect();
    let mut out = Vec::with_capacity(n * m * dim);
    for row in obs.chunks_exact(dim).take(n) {
        for cols in &columns {
            out.extend(cols.iter().map(|&c| row[c]));
        }
    }
    out
}

/// The rotation of [`own_views`] as columns: entry j is the column of a row `width` long
/// (an observation, or a network state without ζ) that column j of the view by `r` takes:
/// `[b, c]` and whatever follows the positions stay, the positions start at UAV r's.
pub fn view_columns(shape: Shape, width: usize, r: usize) -> Vec<usize> {
    let (m, d) = (shape.uavs, shape.per_uav());
    let p0 = 2 * shape.k;
    let positions = (0..m * d).map(|j| p0 + (j + r * d) % (m * d));
    (0..p0).chain(positions).chain(p0 + m * d..width).collect()
}

/// The joint action `a` (`[θ, v(, h)]` per UAV, the fleet's order) as UAV `m` sees it: its own
/// first, then m + 1's, … (mod M), as in [`own_views`].
pub fn own_action(shape: Shape, a: &[f32], m: usize) -> Vec<f32> {
    let d = shape.per_uav();
    [&a[m * d..], &a[..m * d]].concat()
}

/// Named tensors: values (row-major) and shape. What a checkpoint stores of a learner
/// ([`crate::backend::State`]) and of its replay ([`crate::replay::Replay::tensors`]).
pub type Tensors = std::collections::BTreeMap<String, (Vec<f32>, Vec<usize>)>;

/// One named parameter: its shape and values (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Named {
    /// `spread.w`, `l1.w`, …, `out.b`.
    pub name: String,
    /// Its shape.
    pub shape: Vec<i64>,
    /// Its values.
    pub values: Vec<f32>,
}

/// One named parameter: shape and PyTorch `nn.Linear` fan-in.
#[derive(Clone, Debug)]
struct ParamSpec {
    name: String,
    shape: Vec<i64>,
    fan_in: i64,
}

/// All parameters of one network in one flat tensor.
#[derive(Debug)]
pub struct ParamSet {
    /// The storage of all parameters (no autograd: in-place updates go here).
    flat: Tensor,
    /// Names, in spec order (checkpoint keys).
    names: Vec<String>,
    /// Shapes, in spec order.
    shapes: Vec<Vec<i64>>,
    /// The values' bf16 copy for bf16 products ([`crate::bf16`]), when enabled: refreshed by
    /// [`load`](Self::load), [`refresh_half`](Self::refresh_half) and the update's optimiser
    /// steps.
    half: Option<Aligned<u16>>,
}

/// Initial values for `specs`, in order: PyTorch's `nn.Linear` initialisation, every weight and
/// bias `U(±1/√fan_in)`, drawn from `rng` as `f64` and rounded.
fn draw(specs: &[ParamSpec], rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut values: Vec<f32> = Vec::new();
    for s in specs {
        let n: i64 = s.shape.iter().product();
        let bound = 1.0 / (s.fan_in as f64).sqrt();
        values.extend((0..n).map(|_| ((rng.random::<f64>() * 2.0 - 1.0) * bound) as f32));
    }
    values
}

/// The initial weights of TD3's networks with the hidden layers `hidden`, as both backends draw
/// them from `rng`: the actor's parameters first, then both critics' (stacked: per parameter
/// `[2, …]`, Q1's values then Q2's), each in the order `spread.*`, `l1.*` … `out.*`.
pub fn initial_weights(
    layout: InputLayout,
    hidden: &[i64],
    rng: &mut ChaCha8Rng,
) -> (Vec<Named>, Vec<Named>) {
    let named = |specs: Vec<ParamSpec>, rng: &mut ChaCha8Rng| {
        let values = draw(&specs, rng);
        let mut off = 0;
        specs
            .into_iter()
            .map(|s| {
                let n = s.shape.iter().product::<i64>() as usize;
                off += n;
                Named {
                    name: s.name,
                    shape: s.shape,
                    values: values[off - n..off].to_vec(),
                }
            })
            .collect()
    };
    let actor = named(Actor::specs(&layout, hidden), rng);
    let critic = named(TwinCritic::specs(&layout, hidden), rng);
    (actor, critic)
}

/// The actor's Fourier-feature matrix `W` (`fourier.w`, `[position_dim, features]`) for
/// `layout`: each entry `2π·scale·z`, `z ~ N(0, 1)` drawn from `rng` as `f64` and rounded.
pub fn fourier_matrix(layout: &InputLayout, scale: f64, rng: &mut ChaCha8Rng) -> Named {
    let (u, f) = (layout.position_dim(), layout.fourier);
    let values = (0..u * f)
        .map(|_| {
            let z: f64 = rand_distr::StandardNormal.sample(rng);
            (std::f64::consts::TAU * scale * z) as f32
        })
        .collect();
    Named {
        name: "fourier.w".into(),
        shape: vec![u as i64, f as i64],
        values,
    }
}

impl ParamSet {
    fn new(specs: &[ParamSpec], rng: &mut ChaCha8Rng) -> Self {
        Self::from_values(specs, &draw(specs, rng))
    }

    fn from_values(specs: &[ParamSpec], values: &[f32]) -> Self {
        Self {
            flat: Tensor::from_slice(values),
            names: specs.iter().map(|s| s.name.clone()).collect(),
            shapes: specs.iter().map(|s| s.shape.clone()).collect(),
            half: None,
        }
    }

    /// Keeps a bf16 copy of the values beside them (`true`, filled now), or none.
    pub fn keep_half(&mut self, on: bool) {
        self.half = on.then(|| {
            let mut h = Aligned::default();
            h.fit(self.numel() as usize);
            h
        });
        self.refresh_half();
    }

    /// The bf16 copy, when kept.
    pub fn half(&self) -> Option<&[u16]> {
        self.half.as_deref()
    }

    /// The flat storage and the bf16 copy, which the update writes together.
    pub(crate) fn flat_and_half(&mut self) -> (&Tensor, Option<&mut [u16]>) {
        (&self.flat, self.half.as_deref_mut())
    }

    /// Converts the values into the bf16 copy, when kept (after anything but the update's
    /// steps has written them).
    #[allow(unsafe_code)]
    pub fn refresh_half(&mut self) {
        if let Some(h) = self.half.as_deref_mut() {
            // SAFETY: only read, under a unique borrow of the set, and the bf16 copy is a Rust buffer.
            unsafe {
                crate::kernels::with_memory(&[&self.flat], &[], |r, _| {
                    crate::kernels::simd(
                        #[inline(always)]
                        || crate::bf16::convert(r[0], h),
                    );
                })
            };
        }
    }

    /// The flat storage (for the passes, the optimiser, Polyak updates and checkpoints).
    pub(crate) fn flat(&self) -> &Tensor {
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

    /// Every parameter's name, shape and values (a copy), in storage order.
    pub fn named(&self) -> Vec<Named> {
        let values = to_vec(&self.flat);
        let mut off = 0;
        self.names
            .iter()
            .zip(&self.shapes)
            .map(|(name, shape)| {
                let n = shape.iter().product::<i64>() as usize;
                off += n;
                Named {
                    name: name.clone(),
                    shape: shape.clone(),
                    values: values[off - n..off].to_vec(),
                }
            })
            .collect()
    }

    /// Overwrites the values with `given`, which must have this set's names and shapes, in
    /// order (`what` names the network in the error).
    pub fn load_named(&mut self, what: &str, given: &[Named]) -> Result<(), String> {
        let values = flat_values(what, &self.layout(), given)?;
        self.load(&values)
    }

    /// Every parameter's name and shape, in storage order (no values copied).
    pub(crate) fn layout(&self) -> Vec<(String, Vec<i64>)> {
        self.names
            .iter()
            .cloned()
            .zip(self.shapes.iter().cloned())
            .collect()
    }

    /// A deep copy with its own storage (targets start as copies of their online networks),
    /// with a bf16 copy if this one keeps one.
    fn deep_clone(&self, specs: &[ParamSpec]) -> Self {
        let mut p = Self::from_values(specs, &to_vec(&self.flat));
        p.keep_half(self.half.is_some());
        p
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
        self.refresh_half();
        Ok(())
    }
}

/// Checks that `given` has the names and shapes of `want` and returns its values, concatenated.
pub(crate) fn flat_values(
    what: &str,
    want: &[(String, Vec<i64>)],
    given: &[Named],
) -> Result<Vec<f32>, String> {
    let names = |v: &mut dyn Iterator<Item = (&String, &Vec<i64>)>| {
        v.map(|(n, s)| format!("{n}{s:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let same = want.len() == given.len()
        && want.iter().zip(given).all(|((n, s), g)| {
            *n == g.name && *s == g.shape && g.values.len() as i64 == s.iter().product::<i64>()
        });
    if !same {
        return Err(format!(
            "{what}: expected parameters {}, got {}",
            names(&mut want.iter().map(|(n, s)| (n, s))),
            names(&mut given.iter().map(|g| (&g.name, &g.shape)))
        ));
    }
    Ok(given
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .collect())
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

/// The specs of a network of `hidden` layers from `inputs` features to `outputs` values, after
/// the spread layer when trick 3 is on: names `spread.*`, `l1.*` … `lN.*`, `out.*`, each weight
/// `[in, out]` and each bias `[out]` behind the leading dimensions `stack` (`[2]`: both critics).
fn layer_specs(
    layout: &InputLayout,
    hidden: &[i64],
    (inputs, outputs): (i64, i64),
    stack: &[i64],
) -> Vec<ParamSpec> {
    let shape = |dims: &[i64]| [stack, dims].concat();
    // A stacked bias is `[2, 1, out]`, so that it broadcasts over a batched product's rows.
    let bias = |n: i64| {
        if stack.is_empty() {
            shape(&[n])
        } else {
            shape(&[1, n])
        }
    };
    let mut v = Vec::new();
    if layout.dimension_spread {
        let (lo, k2) = (layout.low_dim() as i64, 2 * layout.k as i64);
        v.push(spec("spread.w", &shape(&[lo, k2]), lo));
        v.push(spec("spread.b", &bias(k2), lo));
    }
    let mut widths = vec![inputs];
    widths.extend_from_slice(hidden);
    widths.push(outputs);
    let n = widths.len() - 1;
    for (i, w) in widths.windows(2).enumerate() {
        let name = if i + 1 == n {
            "out".to_owned()
        } else {
            format!("l{}", i + 1)
        };
        v.push(spec(&format!("{name}.w"), &shape(&[w[0], w[1]]), w[0]));
        v.push(spec(&format!("{name}.b"), &bias(w[1]), w[0]));
    }
    v
}

/// The deterministic policy π(s): ReLU hidden layers (two in the paper's model) and a tanh output
/// of one value per action component (2 in the paper's model).
#[derive(Debug)]
pub struct Actor {
    /// Input layout.
    pub layout: InputLayout,
    /// Parameters: [spread.w, spread.b,] l1.w, l1.b, …, lN.w, lN.b, out.w, out.b; weights
    /// `[in, out]`.
    pub(crate) params: ParamSet,
    specs: Vec<ParamSpec>,
}

impl Actor {
    /// A freshly initialised actor with the hidden layers `hidden` (units of each, first to
    /// last).
    pub fn new(layout: InputLayout, hidden: &[i64], rng: &mut ChaCha8Rng) -> Self {
        let specs = Self::specs(&layout, hidden);
        let params = ParamSet::new(&specs, rng);
        Self {
            layout,
            params,
            specs,
        }
    }

    fn specs(layout: &InputLayout, hidden: &[i64]) -> Vec<ParamSpec> {
        let f = layout.actor_feature_dim() as i64;
        layer_specs(layout, hidden, (f, layout.actor_outputs() as i64), &[])
    }

    /// A copy with its own storage.
    pub fn deep_clone(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.deep_clone(&self.specs),
            specs: self.specs.clone(),
        }
    }
}

/// Both critics Q1, Q2 fused: every layer is one batched matmul over a leading dimension of 2.
#[derive(Debug)]
pub struct TwinCritic {
    /// Input layout.
    pub layout: InputLayout,
    /// Parameters: [spread.w [2,lo,2K], spread.b [2,1,2K],] l1.w [2,F+A,H1], l1.b [2,1,H1],
    /// l2.w [2,H1,H2], l2.b [2,1,H2], …, out.w [2,HN,1], out.b [2,1,1].
    pub(crate) params: ParamSet,
    specs: Vec<ParamSpec>,
}

impl TwinCritic {
    /// Two freshly initialised critics with the hidden layers `hidden` (Q1 drawn first, then Q2,
    /// layer by layer).
    pub fn new(layout: InputLayout, hidden: &[i64], rng: &mut ChaCha8Rng) -> Self {
        let specs = Self::specs(&layout, hidden);
        let params = ParamSet::new(&specs, rng);
        Self {
            layout,
            params,
            specs,
        }
    }

    fn specs(layout: &InputLayout, hidden: &[i64]) -> Vec<ParamSpec> {
        let f = (layout.feature_dim() + layout.action_dim()) as i64;
        layer_specs(layout, hidden, (f, 1), &[2])
    }

    /// A copy with its own storage.
    pub fn deep_clone(&self) -> Self {
        Self {
            layout: self.layout,
            params: self.params.deep_clone(&self.specs),
            specs: self.specs.clone(),
        }
    }
}

/// Multiply-adds of one forward pass of the actor and of one critic with the hidden layers
/// `hidden` at batch `b` (for GFLOP/s).
pub fn forward_macs(layout: &InputLayout, hidden: &[i64], b: i64) -> (i64, i64) {
    let f = layout.feature_dim() as i64;
    let spread = if layout.dimension_spread {
        layout.low_dim() as i64 * 2 * layout.k as i64
    } else {
        0
    };
    let na = layout.action_dim() as i64;
    let dense = |inputs: i64, outputs: i64| {
        let mut widths = vec![inputs];
        widths.extend_from_slice(hidden);
        widths.push(outputs);
        widths.windows(2).map(|w| w[0] * w[1]).sum::<i64>()
    };
    let actor = b * (spread + dense(f, na));
    let critic = b * (spread + dense(f + na, 1));
    (actor, critic)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_view_rotates_the_positions_alone_with_or_without_zeta() {
        let shape = Shape {
            k: 1,
            uavs: 3,
            altitude: false,
        };
        // [b, c | p0 p0 p1 p1 p2 p2 | ζ]
        assert_eq!(view_columns(shape, 9, 0), (0..9).collect::<Vec<_>>());
        assert_eq!(view_columns(shape, 9, 1), [0, 1, 4, 5, 6, 7, 2, 3, 8]);
        assert_eq!(view_columns(shape, 8, 2), [0, 1, 6, 7, 2, 3, 4, 5]);
        let obs: Vec<f32> = (0..18).map(|x| x as f32).collect();
        let views = own_views(shape, &obs, 2);
        assert_eq!(views.len(), 2 * 3 * 9);
        assert_eq!(views[9..18], [0., 1., 4., 5., 6., 7., 2., 3., 8.]);
        assert_eq!(views[45..54], [9., 10., 15., 16., 11., 12., 13., 14., 17.]);
    }

    fn layout() -> InputLayout {
        InputLayout::new(4.into(), true, true)
    }

    #[test]
    fn init_is_bounded_like_pytorch_linear() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let a = Actor::new(layout(), &[32, 32], &mut rng);
        let l1 = &a.params.named()[2]; // l1.w, fan_in = 4K = 16
        assert_eq!(
            (l1.name.as_str(), l1.shape.as_slice()),
            ("l1.w", &[16, 32][..])
        );
        let bound = 1.0 / 16f32.sqrt();
        assert!(l1.values.iter().all(|v| v.abs() <= bound));
        let max = l1.values.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(max > 0.9 * bound, "{max}");
    }

    #[test]
    fn named_parameters_round_trip_and_a_wrong_shape_is_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let c = TwinCritic::new(layout(), &[16, 16], &mut rng);
        let mut d = TwinCritic::new(layout(), &[16, 16], &mut rng);
        assert_ne!(c.params.named(), d.params.named());
        d.params.load_named("critic", &c.params.named()).unwrap();
        assert_eq!(c.params.named(), d.params.named());
        let mut bad = c.params.named();
        bad[0].shape = vec![2, 8, 3];
        let e = d.params.load_named("critic", &bad).unwrap_err();
        assert!(
            e.starts_with("critic: expected parameters spread.w[2, 3, 8]"),
            "{e}"
        );
    }
}
