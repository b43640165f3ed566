//! Reads an ONNX model's interface and rewrites its random nodes, so every ML-Agents export
//! runs on tract and sampled actions come from the scenario seed.
//!
//! ML-Agents samples its actions inside the graph: continuous ones through `RandomNormalLike`
//! (`mu + std · N(0,1)`), discrete ones through `Multinomial` on the log-probabilities (our own
//! trainer: `RandomUniformLike` and the Gumbel-max trick). tract has no `Multinomial`, and both
//! backends draw from their own generators, so sampled runs would never repeat. Before a graph
//! reaches a backend, [`rewrite`] replaces every random node:
//!
//! | node | [`Draws::Deterministic`] | [`Draws::Inputs`] (noise fed by the caller) |
//! |---|---|---|
//! | `RandomNormalLike(x)`, mean m, scale s | `0 · x + m` | `m + s · N`, `N` ~ N(0,1) an input |
//! | `RandomUniformLike(x)`, low l, high h | `0 · x + (l + h) / 2` | `l + (h − l) · U`, `U` ~ U(0,1) an input |
//! | `Multinomial(logits)`, one sample | `ArgMax(logits)` | `ArgMax(logits − log(−log U))` (Gumbel-max) |
//!
//! The Gumbel-max sub-graph samples exactly the categorical distribution `softmax(logits)`
//! that `Multinomial` samples. Deterministically the sampled outputs become the mean and the
//! mode, so an export with sampled outputs only (mlagents 0.23 to 0.30) flies too. The nodes
//! added (`Constant`, `Mul`, `Add`, `Neg`, `Log`, `ArgMax`, `Cast`, `Identity`) mean the same
//! from opset 7 on (scalar broadcasting), which covers the opset-9 graphs ML-Agents writes;
//! an older graph is refused. Random nodes inside sub-graphs (`If`, `Loop` bodies) are not
//! looked for.
//!
//! The noise inputs are `[B, W]`: the width `W` of each is the width of the tensor its node
//! samples like, which only a backend's shape inference knows; so the deterministic rewrite
//! can also output each such tensor (`reforest_like_K`, [`Draws::Probe`]), whose shape is
//! read once at load, and the sampled rewrite is made from the widths it gives.
//!
//! [`describe`] lists a model's graph inputs and outputs straight from the protobuf, for
//! `reforest model inspect` on files that do not fit the interface (or do not load at all).

use crate::onnx_writer::{
    Attr, DType, Dim, Field, Node, Tensor, ValueInfo, encode_node, get_varint, map_fields, put_msg,
    read_fields,
};

/// The random operators of the ONNX standard: the first three are rewritten, the others
/// refused with a sentence.
pub const RANDOM_OPS: [&str; 6] = [
    "RandomNormalLike",
    "RandomUniformLike",
    "Multinomial",
    "RandomNormal",
    "RandomUniform",
    "Bernoulli",
];
/// The oldest opset the rewrite's nodes mean the same in (`Mul` and `Add` broadcast from 7).
pub const MIN_OPSET: i64 = 7;

/// Prefix of the noise inputs the sampled rewrite adds (`reforest_noise_0`, …).
pub const NOISE_PREFIX: &str = "reforest_noise_";
/// Prefix of the outputs the deterministic rewrite adds, one per random node: the tensor it
/// samples like (`reforest_like_0`, …), whose shape gives the noise width.
pub const LIKE_PREFIX: &str = "reforest_like_";

/// What a random node draws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// `mean + scale · N(0,1)` (`RandomNormalLike`).
    Normal {
        /// The `mean` attribute.
        mean: f32,
        /// The `scale` attribute.
        scale: f32,
    },
    /// `low + (high − low) · U(0,1)` (`RandomUniformLike`).
    Uniform {
        /// The `low` attribute.
        low: f32,
        /// The `high` attribute.
        high: f32,
    },
    /// One index per row, drawn from `softmax(logits)` (`Multinomial`, `sample_size` 1).
    Categorical {
        /// The output element type (`TensorProto.DataType`; `Multinomial`'s default is int32).
        dtype: i64,
    },
}

impl Distribution {
    /// The noise the caller feeds for this node: standard normal, or uniform in (0, 1).
    pub fn noise(&self) -> Noise {
        match self {
            Distribution::Normal { .. } => Noise::Normal,
            Distribution::Uniform { .. } | Distribution::Categorical { .. } => Noise::Uniform,
        }
    }
}

/// The kind of values a noise input takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Noise {
    /// Standard normal.
    Normal,
    /// Uniform in the open interval (0, 1).
    Uniform,
}

/// One random node of a graph.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomNode {
    /// Its operator (`RandomNormalLike`, `RandomUniformLike`, `Multinomial`).
    pub op: String,
    /// Its node name (may be empty).
    pub name: String,
    /// What it draws.
    pub distribution: Distribution,
    /// The tensor its draws take the shape of (the `Like` input, or the logits).
    pub like: String,
    /// Its output.
    pub output: String,
}

/// How [`rewrite`] replaces the random nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Draws<'a> {
    /// No draws: means and modes.
    Deterministic,
    /// As `Deterministic`, plus the `reforest_like_K` outputs (to learn the noise widths; kept
    /// out of the graph a policy runs, where extra outputs cost tract its fusions).
    Probe,
    /// Draws from noise inputs `reforest_noise_K` of `[B, widths[K]]`.
    Inputs(&'a [usize]),
}

/// The random nodes of `model`'s main graph, in graph order; an error names a random node
/// that cannot be rewritten.
pub fn random_nodes(model: &[u8]) -> Result<Vec<RandomNode>, String> {
    let mut found = Vec::new();
    for node in graph_nodes(model)? {
        let node = node?;
        let distribution = match node.op.as_str() {
            "RandomNormalLike" => Distribution::Normal {
                mean: node.float("mean").unwrap_or(0.0),
                scale: node.float("scale").unwrap_or(1.0),
            },
            "RandomUniformLike" => Distribution::Uniform {
                low: node.float("low").unwrap_or(0.0),
                high: node.float("high").unwrap_or(1.0),
            },
            "Multinomial" => {
                let samples = node.int("sample_size").unwrap_or(1);
                if samples != 1 {
                    return Err(format!(
                        "node `{}` (Multinomial) draws {samples} samples a row; only 1 (as ML-Agents exports) is supported",
                        node.name
                    ));
                }
                let dtype = node.int("dtype").unwrap_or(DType::I32 as i64);
                if dtype != DType::I32 as i64 && dtype != DType::I64 as i64 {
                    return Err(format!(
                        "node `{}` (Multinomial) gives element type {dtype}; ONNX allows int32 (6) or int64 (7)",
                        node.name
                    ));
                }
                Distribution::Categorical { dtype }
            }
            op if RANDOM_OPS.contains(&op) => {
                return Err(format!(
                    "node `{}` ({}) is a random operator this runtime does not rewrite; exports sample with RandomNormalLike, RandomUniformLike or Multinomial",
                    node.name, node.op
                ));
            }
            _ => continue,
        };
        if let Distribution::Normal { .. } | Distribution::Uniform { .. } = distribution {
            if let Some(dtype) = node.int("dtype").filter(|&d| d != DType::F32 as i64) {
                return Err(format!(
                    "node `{}` ({}) draws element type {dtype}; only float32 is supported",
                    node.name, node.op
                ));
            }
        }
        let (Some(like), Some(output)) = (node.inputs.first(), node.outputs.first()) else {
            return Err(format!(
                "node `{}` ({}) lacks its input or output",
                node.name, node.op
            ));
        };
        found.push(RandomNode {
            op: node.op.clone(),
            name: node.name.clone(),
            distribution,
            like: like.clone(),
            output: output.clone(),
        });
    }
    Ok(found)
}

/// `model` with each of its random nodes (`nodes`, from [`random_nodes`]) replaced as `draws`
/// says; every other byte is copied as it is.
pub fn rewrite(model: &[u8], nodes: &[RandomNode], draws: Draws<'_>) -> Result<Vec<u8>, String> {
    if let Draws::Inputs(widths) = draws {
        assert_eq!(widths.len(), nodes.len(), "one noise width per random node");
    }
    if nodes.is_empty() {
        return Ok(model.to_vec());
    }
    let declared = describe(model)?;
    if declared.opset < MIN_OPSET {
        return Err(format!(
            "its opset is {}; rewriting random nodes needs opset {MIN_OPSET} or later (broadcasting `Mul` / `Add`)",
            declared.opset
        ));
    }
    let taken: Vec<&str> = declared
        .inputs
        .iter()
        .chain(&declared.outputs)
        .map(|d| d.name.as_str())
        .filter(|n| n.starts_with("reforest_"))
        .collect();
    if !taken.is_empty() {
        return Err(format!(
            "it already uses the names `{}`; the prefix `reforest_` is reserved for the rewrite",
            taken.join("`, `")
        ));
    }
    let mut replaced = 0;
    // ModelProto.graph (7) -> GraphProto.node (1); new inputs (11) and outputs (12) appended.
    let out = map_fields(model, &[7], &mut |_, graph| {
        let mut out = Vec::with_capacity(graph.len() + 1024);
        let mut extra_io = Vec::new();
        for field in read_fields(graph)? {
            let Some(payload) = field.payload.filter(|_| field.number == 1) else {
                out.extend_from_slice(field.raw);
                continue;
            };
            let node = NodeView::parse(payload)?;
            let Some(k) = nodes
                .iter()
                .position(|r| r.op == node.op && node.outputs.first() == Some(&r.output))
            else {
                out.extend_from_slice(field.raw);
                continue;
            };
            replaced += 1;
            let mut sub = SubGraph::new(k);
            match draws {
                Draws::Deterministic => sub.deterministic(&nodes[k]),
                Draws::Probe => {
                    sub.deterministic(&nodes[k]);
                    // The tensor itself, not its `Shape`: tract's `Shape` gives symbolic
                    // dimensions, which `ort` cannot hand over.
                    let like = format!("{LIKE_PREFIX}{k}");
                    sub.push("Identity", &[&nodes[k].like], vec![], &like);
                    extra_io.push((
                        12,
                        ValueInfo {
                            name: like,
                            dtype: DType::F32,
                            dims: None,
                        },
                    ));
                }
                Draws::Inputs(widths) => {
                    let noise = format!("{NOISE_PREFIX}{k}");
                    sub.sampled(&nodes[k], &noise);
                    extra_io.push((
                        11,
                        ValueInfo {
                            name: noise,
                            dtype: DType::F32,
                            dims: Some(vec![Dim::Named("batch"), Dim::Fixed(widths[k] as i64)]),
                        },
                    ));
                }
            }
            for n in &sub.nodes {
                put_msg(&mut out, 1, &encode_node(n));
            }
        }
        for (number, v) in extra_io {
            put_msg(&mut out, number, &v.encode());
        }
        Ok(out)
    })?;
    if replaced != nodes.len() {
        return Err(format!(
            "found {replaced} of its {} random nodes in the graph",
            nodes.len()
        ));
    }
    Ok(out)
}

/// The nodes that replace one random node, writing its output.
struct SubGraph {
    k: usize,
    nodes: Vec<Node>,
}

impl SubGraph {
    fn new(k: usize) -> Self {
        SubGraph {
            k,
            nodes: Vec::new(),
        }
    }

    /// A fresh value name, private to this rewrite.
    fn value(&self, what: &str) -> String {
        format!("reforest_{}_{what}", self.k)
    }

    fn push(&mut self, op: &str, inputs: &[&str], attrs: Vec<(&str, Attr)>, out: &str) {
        self.nodes.push(Node {
            op: op.into(),
            name: format!("reforest_{}_{}_{op}", self.k, self.nodes.len()),
            inputs: inputs.iter().map(|s| (*s).to_owned()).collect(),
            outputs: vec![out.to_owned()],
            attrs: attrs.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
        });
    }

    /// A scalar f32 constant.
    fn scalar(&mut self, what: &str, v: f32) -> String {
        let name = self.value(what);
        let t = Tensor::f32("", &[], &[v]);
        self.push("Constant", &[], vec![("value", Attr::Tensor(t))], &name);
        name
    }

    /// `a · x + b` into `out`.
    fn affine(&mut self, x: &str, a: f32, b: f32, out: &str) {
        let a = self.scalar("a", a);
        let b = self.scalar("b", b);
        let ax = self.value("ax");
        self.push("Mul", &[x, &a], vec![], &ax);
        self.push("Add", &[&ax, &b], vec![], out);
    }

    /// The row-wise arg-max of `x` into `out`, as `dtype`.
    fn argmax(&mut self, x: &str, dtype: i64, out: &str) {
        let attrs = vec![("axis", Attr::Int(1)), ("keepdims", Attr::Int(1))];
        if dtype == DType::I64 as i64 {
            self.push("ArgMax", &[x], attrs, out);
        } else {
            let idx = self.value("argmax");
            self.push("ArgMax", &[x], attrs, &idx);
            self.push("Cast", &[&idx], vec![("to", Attr::Int(dtype))], out);
        }
    }

    fn deterministic(&mut self, r: &RandomNode) {
        match r.distribution {
            Distribution::Normal { mean, .. } => self.affine(&r.like, 0.0, mean, &r.output),
            Distribution::Uniform { low, high } => {
                self.affine(&r.like, 0.0, 0.5 * (low + high), &r.output)
            }
            Distribution::Categorical { dtype } => self.argmax(&r.like, dtype, &r.output),
        }
    }

    fn sampled(&mut self, r: &RandomNode, noise: &str) {
        match r.distribution {
            Distribution::Normal { mean, scale } => self.affine(noise, scale, mean, &r.output),
            Distribution::Uniform { low, high } => self.affine(noise, high - low, low, &r.output),
            Distribution::Categorical { dtype } => {
                // Gumbel-max: argmax(logits + g), g = -log(-log U).
                let (l1, n1, l2, g, z) = (
                    self.value("log_u"),
                    self.value("neg_log_u"),
                    self.value("log_neg_log_u"),
                    self.value("gumbel"),
                    self.value("perturbed"),
                );
                self.push("Log", &[noise], vec![], &l1);
                self.push("Neg", &[&l1], vec![], &n1);
                self.push("Log", &[&n1], vec![], &l2);
                self.push("Neg", &[&l2], vec![], &g);
                self.push("Add", &[&r.like, &g], vec![], &z);
                self.argmax(&z, dtype, &r.output);
            }
        }
    }
}

/// A graph input or output as the file declares it.
#[derive(Debug, Clone, PartialEq)]
pub struct Declared {
    /// Its name.
    pub name: String,
    /// Its element type's name (`float32`, `int64`, …).
    pub dtype: String,
    /// Its dimensions: a size, or a name for a free one.
    pub dims: Vec<Result<i64, String>>,
}

impl Declared {
    /// The shape as `[batch,1,16,16]`.
    pub fn shape(&self) -> String {
        let dims: Vec<String> = self
            .dims
            .iter()
            .map(|d| match d {
                Ok(n) => n.to_string(),
                Err(s) if s.is_empty() => "?".into(),
                Err(s) => s.clone(),
            })
            .collect();
        format!("[{}]", dims.join(","))
    }
}

/// What [`describe`] reads from a model file.
#[derive(Debug, Clone, PartialEq)]
pub struct Description {
    /// `producer_name` and `producer_version`.
    pub producer: String,
    /// The default-domain opset.
    pub opset: i64,
    /// Graph inputs that are not initializers.
    pub inputs: Vec<Declared>,
    /// Graph outputs.
    pub outputs: Vec<Declared>,
    /// The random operators in the graph (op names, in order).
    pub random_ops: Vec<String>,
}

/// A model's declared interface, read from the protobuf alone (no backend).
pub fn describe(model: &[u8]) -> Result<Description, String> {
    let mut d = Description {
        producer: String::new(),
        opset: 0,
        inputs: Vec::new(),
        outputs: Vec::new(),
        random_ops: Vec::new(),
    };
    let (mut name, mut version) = (String::new(), String::new());
    let mut graph = None;
    for f in read_fields(model)? {
        match (f.number, f.payload) {
            (2, Some(p)) => name = String::from_utf8_lossy(p).into_owned(),
            (3, Some(p)) => version = String::from_utf8_lossy(p).into_owned(),
            (7, Some(p)) => graph = Some(p),
            (8, Some(p)) => {
                let (mut domain, mut v) = (String::new(), 0);
                for g in read_fields(p)? {
                    match (g.number, g.payload) {
                        (1, Some(s)) => domain = String::from_utf8_lossy(s).into_owned(),
                        (2, None) => v = varint(&g)? as i64,
                        _ => {}
                    }
                }
                if domain.is_empty() || domain == "ai.onnx" {
                    d.opset = v;
                }
            }
            _ => {}
        }
    }
    d.producer = format!("{name} {version}").trim().to_owned();
    let graph = graph.ok_or("the file has no graph (ModelProto field 7)")?;
    let mut initializers = Vec::new();
    for f in read_fields(graph)? {
        if let (5, Some(p)) = (f.number, f.payload) {
            for t in read_fields(p)? {
                if let (8, Some(s)) = (t.number, t.payload) {
                    initializers.push(String::from_utf8_lossy(s).into_owned());
                }
            }
        }
    }
    for f in read_fields(graph)? {
        match (f.number, f.payload) {
            (1, Some(p)) => {
                let n = NodeView::parse(p)?;
                if RANDOM_OPS.contains(&n.op.as_str()) {
                    d.random_ops.push(n.op);
                }
            }
            (11, Some(p)) => {
                let v = declared(p)?;
                if !initializers.contains(&v.name) {
                    d.inputs.push(v);
                }
            }
            (12, Some(p)) => d.outputs.push(declared(p)?),
            _ => {}
        }
    }
    Ok(d)
}

fn declared(value_info: &[u8]) -> Result<Declared, String> {
    let mut v = Declared {
        name: String::new(),
        dtype: "?".into(),
        dims: Vec::new(),
    };
    for f in read_fields(value_info)? {
        match (f.number, f.payload) {
            (1, Some(p)) => v.name = String::from_utf8_lossy(p).into_owned(),
            (2, Some(type_proto)) => {
                for t in read_fields(type_proto)? {
                    // TypeProto: tensor_type 1; sequence 4, map 5, sparse 8, optional 9.
                    let (1, Some(tensor)) = (t.number, t.payload) else {
                        if matches!(t.number, 4 | 5 | 8 | 9) {
                            v.dtype = "non-tensor".into();
                        }
                        continue;
                    };
                    for x in read_fields(tensor)? {
                        match (x.number, x.payload) {
                            (1, None) => v.dtype = dtype_name(varint(&x)? as i64).into(),
                            (2, Some(shape)) => {
                                for dim in read_fields(shape)? {
                                    let Some(dim) = dim.payload else { continue };
                                    let mut value = Err(String::new());
                                    for e in read_fields(dim)? {
                                        match (e.number, e.payload) {
                                            (1, None) => value = Ok(varint(&e)? as i64),
                                            (2, Some(s)) => {
                                                value = Err(String::from_utf8_lossy(s).into_owned())
                                            }
                                            _ => {}
                                        }
                                    }
                                    v.dims.push(value);
                                }
                            }
                            _ => {}
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(v)
}

/// `TensorProto.DataType` names.
fn dtype_name(t: i64) -> &'static str {
    match t {
        1 => "float32",
        2 => "uint8",
        3 => "int8",
        5 => "int16",
        6 => "int32",
        7 => "int64",
        9 => "bool",
        10 => "float16",
        11 => "float64",
        _ => "other",
    }
}

/// A node as read from its `NodeProto` bytes.
struct NodeView<'a> {
    op: String,
    name: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    attrs: Vec<(String, Vec<Field<'a>>)>,
}

impl<'a> NodeView<'a> {
    fn parse(node: &'a [u8]) -> Result<Self, String> {
        let mut n = NodeView {
            op: String::new(),
            name: String::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            attrs: Vec::new(),
        };
        let text = |p: &[u8]| String::from_utf8_lossy(p).into_owned();
        for f in read_fields(node)? {
            match (f.number, f.payload) {
                (1, Some(p)) => n.inputs.push(text(p)),
                (2, Some(p)) => n.outputs.push(text(p)),
                (3, Some(p)) => n.name = text(p),
                (4, Some(p)) => n.op = text(p),
                (5, Some(p)) => {
                    let fields = read_fields(p)?;
                    let name = fields
                        .iter()
                        .find(|a| a.number == 1)
                        .and_then(|a| a.payload)
                        .map(text)
                        .unwrap_or_default();
                    n.attrs.push((name, fields));
                }
                _ => {}
            }
        }
        Ok(n)
    }

    fn attr(&self, name: &str, number: u32) -> Option<&Field<'a>> {
        self.attrs
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, fs)| fs.iter().find(|f| f.number == number))
    }

    /// An `f` (field 2, fixed32) attribute.
    fn float(&self, name: &str) -> Option<f32> {
        let raw = self.attr(name, 2)?.raw;
        let bytes: [u8; 4] = raw.get(raw.len().checked_sub(4)?..)?.try_into().ok()?;
        Some(f32::from_le_bytes(bytes))
    }

    /// An `i` (field 3, varint) attribute.
    fn int(&self, name: &str) -> Option<i64> {
        self.attr(name, 3)
            .and_then(|f| varint(f).ok())
            .map(|v| v as i64)
    }
}

/// The value of a varint field.
fn varint(f: &Field<'_>) -> Result<u64, String> {
    let mut pos = 0;
    get_varint(f.raw, &mut pos)?; // the key
    get_varint(f.raw, &mut pos)
}

/// The nodes of the model's main graph.
fn graph_nodes(model: &[u8]) -> Result<Vec<Result<NodeView<'_>, String>>, String> {
    let graph = read_fields(model)?
        .into_iter()
        .find(|f| f.number == 7)
        .and_then(|f| f.payload)
        .ok_or("the file has no graph (ModelProto field 7)")?;
    Ok(read_fields(graph)?
        .into_iter()
        .filter(|f| f.number == 1)
        .filter_map(|f| f.payload)
        .map(NodeView::parse)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx_writer::Graph;

    /// logits [B,3] -> Multinomial -> y; x -> RandomNormalLike(mean 1, scale 2) -> z.
    fn random_model() -> Vec<u8> {
        random_model_at(9)
    }

    fn random_model_at(opset: i64) -> Vec<u8> {
        let mut g = Graph::new();
        let l = g.input("logits", DType::F32, &[Dim::Named("batch"), Dim::Fixed(3)]);
        g.node(
            "Multinomial",
            &[&l],
            vec![("dtype", Attr::Int(7))],
            Some("y"),
        );
        g.node(
            "RandomNormalLike",
            &[&l],
            vec![("mean", Attr::Float(1.0)), ("scale", Attr::Float(2.0))],
            Some("z"),
        );
        g.output("y", DType::I64, &[Dim::Named("batch"), Dim::Fixed(1)]);
        g.output("z", DType::F32, &[Dim::Named("batch"), Dim::Fixed(3)]);
        g.to_model_bytes(opset)
    }

    #[test]
    fn random_nodes_are_found_with_their_attributes() {
        let nodes = random_nodes(&random_model()).expect("parses");
        assert_eq!(nodes.len(), 2);
        assert_eq!(
            nodes[0].distribution,
            Distribution::Categorical { dtype: 7 }
        );
        assert_eq!(
            (nodes[0].like.as_str(), nodes[0].output.as_str()),
            ("logits", "y")
        );
        assert_eq!(
            nodes[1].distribution,
            Distribution::Normal {
                mean: 1.0,
                scale: 2.0
            }
        );
    }

    #[test]
    fn rewrites_leave_no_random_node_and_declare_their_inputs() {
        let model = random_model();
        let nodes = random_nodes(&model).expect("parses");
        let det = rewrite(&model, &nodes, Draws::Deterministic).expect("rewrites");
        assert!(random_nodes(&det).expect("parses").is_empty());
        assert_eq!(describe(&det).expect("describes").outputs.len(), 2);
        let probe = rewrite(&model, &nodes, Draws::Probe).expect("rewrites");
        let d = describe(&probe).expect("describes");
        let outs: Vec<&str> = d.outputs.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(outs, ["y", "z", "reforest_like_0", "reforest_like_1"]);
        assert_eq!(d.inputs.len(), 1);
        let sampled = rewrite(&model, &nodes, Draws::Inputs(&[3, 3])).expect("rewrites");
        let d = describe(&sampled).expect("describes");
        let ins: Vec<String> = d
            .inputs
            .iter()
            .map(|i| format!("{}{}", i.name, i.shape()))
            .collect();
        assert_eq!(
            ins,
            [
                "logits[batch,3]",
                "reforest_noise_0[batch,3]",
                "reforest_noise_1[batch,3]"
            ]
        );
        assert!(d.random_ops.is_empty());
        let mut missing = nodes.clone();
        missing[0].output = "nope".into();
        let e = rewrite(&model, &missing, Draws::Deterministic).expect_err("a node not found");
        assert!(e.contains("1 of its 2"), "{e}");
        // Graphs older than opset 7 do not broadcast as the rewrite needs.
        let e = rewrite(&random_model_at(6), &nodes, Draws::Deterministic).expect_err("opset 6");
        assert!(e.contains("opset is 6"), "{e}");
    }

    #[test]
    fn unsupported_random_nodes_are_named() {
        let mut g = Graph::new();
        let l = g.input("l", DType::F32, &[Dim::Named("batch"), Dim::Fixed(3)]);
        g.node(
            "Multinomial",
            &[&l],
            vec![("sample_size", Attr::Int(4))],
            Some("y"),
        );
        g.name_last_node("/Multinomial");
        g.output("y", DType::I32, &[Dim::Named("batch"), Dim::Fixed(4)]);
        let e = random_nodes(&g.to_model_bytes(9)).expect_err("4 samples");
        assert!(
            e.contains("`/Multinomial`") && e.contains("4 samples"),
            "{e}"
        );
    }
}
