//! A small ONNX writer: protobuf encoding of the few messages a feed-forward graph needs.
//!
//! This is what the tests and `reforest bench policy` use to build policies in the ML-Agents
//! interface without Python: good models, models with wrong names, shapes or dtypes, a model
//! that outputs NaN, and a model of the bundled shape for timing. The trainer exports its real
//! policies with `onnx.helper`; both must load the same way.
//!
//! Only what ONNX readers need is written: `ModelProto { ir_version, opset_import,
//! producer_name, graph }`, nodes with int / float / ints / tensor attributes, initializers as
//! raw little-endian data, and typed graph inputs and outputs whose dimensions are either fixed
//! or named (a symbolic batch dimension).

/// ONNX tensor element types used here (values of `TensorProto.DataType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// 32-bit float.
    F32 = 1,
    /// 32-bit signed integer.
    I32 = 6,
    /// 64-bit signed integer.
    I64 = 7,
}

/// One dimension of a graph input or output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A named, free size (the batch).
    Named(&'static str),
}

/// A node attribute value.
#[derive(Debug, Clone, PartialEq)]
pub enum Attr {
    /// An integer.
    Int(i64),
    /// A float.
    Float(f32),
    /// A list of integers.
    Ints(Vec<i64>),
    /// A tensor (for `Constant`).
    Tensor(Tensor),
}

/// A constant tensor: an initializer or a `Constant` node's value.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Its name in the graph (empty inside an attribute).
    pub name: String,
    /// Its shape.
    pub dims: Vec<i64>,
    /// Its element type.
    pub dtype: DType,
    /// Little-endian bytes.
    pub raw: Vec<u8>,
}

impl Tensor {
    /// A float tensor.
    pub fn f32(name: &str, dims: &[i64], values: &[f32]) -> Tensor {
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Tensor::from_le_bytes(name, dims, DType::F32, values.len(), raw)
    }

    /// A 64-bit integer tensor.
    pub fn i64(name: &str, dims: &[i64], values: &[i64]) -> Tensor {
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Tensor::from_le_bytes(name, dims, DType::I64, values.len(), raw)
    }

    fn from_le_bytes(name: &str, dims: &[i64], dtype: DType, count: usize, raw: Vec<u8>) -> Tensor {
        assert_eq!(
            dims.iter().product::<i64>() as usize,
            count,
            "{name}: dims vs data"
        );
        Tensor {
            name: name.into(),
            dims: dims.to_vec(),
            dtype,
            raw,
        }
    }
}

/// One graph node (`NodeProto`).
#[derive(Debug, Clone)]
pub(crate) struct Node {
    pub(crate) op: String,
    pub(crate) name: String,
    pub(crate) inputs: Vec<String>,
    pub(crate) outputs: Vec<String>,
    pub(crate) attrs: Vec<(String, Attr)>,
}

/// A typed graph input or output (`ValueInfoProto`).
#[derive(Debug, Clone)]
pub(crate) struct ValueInfo {
    pub(crate) name: String,
    pub(crate) dtype: DType,
    /// `None`: no shape is declared (a reader infers it).
    pub(crate) dims: Option<Vec<Dim>>,
}

/// A graph under construction; [`Graph::to_model_bytes`] serialises it as an ONNX model.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    initializers: Vec<Tensor>,
    inputs: Vec<ValueInfo>,
    outputs: Vec<ValueInfo>,
    counter: usize,
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Declares a graph input.
    pub fn input(&mut self, name: &str, dtype: DType, dims: &[Dim]) -> String {
        self.inputs.push(ValueInfo {
            name: name.into(),
            dtype,
            dims: Some(dims.to_vec()),
        });
        name.into()
    }

    /// Declares a graph output (the value named `name` must be produced by a node).
    pub fn output(&mut self, name: &str, dtype: DType, dims: &[Dim]) {
        self.outputs.push(ValueInfo {
            name: name.into(),
            dtype,
            dims: Some(dims.to_vec()),
        });
    }

    /// Adds an initializer and returns its name.
    pub fn constant(&mut self, tensor: Tensor) -> String {
        let name = tensor.name.clone();
        self.initializers.push(tensor);
        name
    }

    /// Adds a node with one output, named after the op unless `out` names it.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attrs: Vec<(&str, Attr)>,
        out: Option<&str>,
    ) -> String {
        self.counter += 1;
        let output = out.map_or_else(|| format!("{op}_{}", self.counter), str::to_owned);
        self.nodes.push(Node {
            op: op.into(),
            name: format!("{op}_node_{}", self.counter),
            inputs: inputs.iter().map(|s| (*s).to_owned()).collect(),
            outputs: vec![output.clone()],
            attrs: attrs.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
        });
        output
    }

    /// Renames the most recently added node (tract picks a few ops, such as
    /// `RandomNormalLike`, by a node name that ends in the op's suffix).
    pub fn name_last_node(&mut self, name: &str) {
        if let Some(node) = self.nodes.last_mut() {
            node.name = name.into();
        }
    }

    /// Renames a value everywhere: node inputs and outputs, graph inputs and outputs.
    pub fn rename_value(&mut self, old: &str, new: &str) {
        let swap = |s: &mut String| {
            if s == old {
                *s = new.to_owned();
            }
        };
        for n in &mut self.nodes {
            n.inputs
                .iter_mut()
                .chain(n.outputs.iter_mut())
                .for_each(swap);
        }
        for v in self.inputs.iter_mut().chain(self.outputs.iter_mut()) {
            swap(&mut v.name);
        }
    }

    /// A `Constant` node producing `tensor` under `out`.
    pub fn constant_node(&mut self, tensor: Tensor, out: &str) -> String {
        let mut value = tensor;
        value.name.clear();
        self.node(
            "Constant",
            &[],
            vec![("value", Attr::Tensor(value))],
            Some(out),
        )
    }

    /// `x · W + b` with a dense layer's parameters as initializers (`w` row-major `[k, n]`).
    pub fn dense(&mut self, x: &str, w: &[f32], b: &[f32], k: usize, n: usize) -> String {
        assert_eq!(w.len(), k * n);
        assert_eq!(b.len(), n);
        self.counter += 1;
        let c = self.counter;
        let w = self.constant(Tensor::f32(
            &format!("dense{c}.w"),
            &[k as i64, n as i64],
            w,
        ));
        let b = self.constant(Tensor::f32(&format!("dense{c}.b"), &[n as i64], b));
        self.node("Gemm", &[x, &w, &b], vec![], None)
    }

    /// Serialises the graph as an ONNX model (IR version 8, default opset `opset`).
    pub fn to_model_bytes(&self, opset: i64) -> Vec<u8> {
        let mut graph = Vec::new();
        for node in &self.nodes {
            put_msg(&mut graph, 1, &encode_node(node));
        }
        put_str(&mut graph, 2, "reforest");
        for t in &self.initializers {
            put_msg(&mut graph, 5, &encode_tensor(t));
        }
        for v in &self.inputs {
            put_msg(&mut graph, 11, &v.encode());
        }
        for v in &self.outputs {
            put_msg(&mut graph, 12, &v.encode());
        }

        let mut model = Vec::new();
        put_varint_field(&mut model, 1, 8); // ir_version
        put_str(&mut model, 2, "reforest-onnx-writer");
        put_msg(&mut model, 7, &graph);
        let mut opset_id = Vec::new();
        put_str(&mut opset_id, 1, "");
        put_varint_field(&mut opset_id, 2, opset as u64);
        put_msg(&mut model, 8, &opset_id);
        model
    }
}

/// Rewrites a model so that the first dimension of every graph input and output that is free
/// (named, or unnamed) becomes `batch`; every other byte is copied as it is.
///
/// tract plans a graph with fixed shapes much better than one with a symbolic batch (the
/// reference policy runs in 43 us instead of 76 us at batch 1), and an agent always runs
/// batch 1; so the ONNX policy runs a copy made fixed for each batch size it sees.
pub fn with_fixed_batch(model: &[u8], batch: i64) -> Result<Vec<u8>, String> {
    // ModelProto.graph (7) -> GraphProto.input (11) / output (12) -> ValueInfoProto.type (2)
    // -> TypeProto.tensor_type (1) -> shape (2) -> TensorShapeProto.dim (1), the first only.
    map_fields(model, &[7], &mut |_, graph| {
        map_fields(graph, &[11, 12], &mut |_, value_info| {
            map_fields(value_info, &[2], &mut |_, type_proto| {
                map_fields(type_proto, &[1], &mut |_, tensor| {
                    map_fields(tensor, &[2], &mut |_, shape| {
                        let mut first = true;
                        map_fields(shape, &[1], &mut |_, dim| {
                            if !std::mem::take(&mut first) {
                                return Ok(dim.to_vec());
                            }
                            let fixed = read_fields(dim)?.iter().any(|f| f.number == 1);
                            if fixed {
                                Ok(dim.to_vec())
                            } else {
                                let mut d = Vec::new();
                                put_varint_field(&mut d, 1, batch as u64);
                                Ok(d)
                            }
                        })
                    })
                })
            })
        })
    })
}

/// One protobuf field: its number, and its whole encoding (key included) or, for
/// length-delimited fields, also the payload.
pub(crate) struct Field<'a> {
    pub(crate) number: u32,
    pub(crate) raw: &'a [u8],
    pub(crate) payload: Option<&'a [u8]>,
}

pub(crate) fn get_varint(buf: &[u8], pos: &mut usize) -> Result<u64, String> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf.get(*pos).ok_or("truncated protobuf varint")?;
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b < 0x80 {
            return Ok(v);
        }
    }
    Err("protobuf varint longer than 10 bytes".into())
}

pub(crate) fn read_fields(msg: &[u8]) -> Result<Vec<Field<'_>>, String> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < msg.len() {
        let start = pos;
        let key = get_varint(msg, &mut pos)?;
        let number = u32::try_from(key >> 3).map_err(|_| "protobuf field number too large")?;
        let mut payload = None;
        match key & 7 {
            0 => {
                get_varint(msg, &mut pos)?;
            }
            1 => pos += 8,
            5 => pos += 4,
            2 => {
                let len = usize::try_from(get_varint(msg, &mut pos)?)
                    .map_err(|_| "protobuf length too large")?;
                let end = pos.checked_add(len).ok_or("protobuf length overflows")?;
                payload = Some(msg.get(pos..end).ok_or("truncated protobuf field")?);
                pos = end;
            }
            w => return Err(format!("unsupported protobuf wire type {w}")),
        }
        let raw = msg.get(start..pos).ok_or("truncated protobuf field")?;
        out.push(Field {
            number,
            raw,
            payload,
        });
    }
    Ok(out)
}

type Rewrite<'f> = dyn FnMut(u32, &[u8]) -> Result<Vec<u8>, String> + 'f;

/// Copies `msg`, replacing the payload of each length-delimited field numbered in `which`
/// by what `f` makes of it.
pub(crate) fn map_fields(
    msg: &[u8],
    which: &[u32],
    f: &mut Rewrite<'_>,
) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(msg.len());
    for field in read_fields(msg)? {
        match field.payload {
            Some(p) if which.contains(&field.number) => {
                put_bytes(&mut out, field.number, &f(field.number, p)?)
            }
            _ => out.extend_from_slice(field.raw),
        }
    }
    Ok(out)
}

fn encode_attr(name: &str, attr: &Attr) -> Vec<u8> {
    // AttributeProto: name 1, f 2, i 3, t 5, ints 8, type 20.
    let mut a = Vec::new();
    put_str(&mut a, 1, name);
    match attr {
        Attr::Float(f) => {
            put_key(&mut a, 2, 5);
            a.extend_from_slice(&f.to_le_bytes());
            put_varint_field(&mut a, 20, 1);
        }
        Attr::Int(i) => {
            put_varint_field(&mut a, 3, *i as u64);
            put_varint_field(&mut a, 20, 2);
        }
        Attr::Tensor(t) => {
            put_msg(&mut a, 5, &encode_tensor(t));
            put_varint_field(&mut a, 20, 4);
        }
        Attr::Ints(v) => {
            for i in v {
                put_varint_field(&mut a, 8, *i as u64);
            }
            put_varint_field(&mut a, 20, 7);
        }
    }
    a
}

fn encode_tensor(t: &Tensor) -> Vec<u8> {
    // TensorProto: dims 1, data_type 2, name 8, raw_data 9.
    let mut m = Vec::new();
    for d in &t.dims {
        put_varint_field(&mut m, 1, *d as u64);
    }
    put_varint_field(&mut m, 2, t.dtype as u64);
    if !t.name.is_empty() {
        put_str(&mut m, 8, &t.name);
    }
    put_bytes(&mut m, 9, &t.raw);
    m
}

/// A `NodeProto`: input 1, output 2, name 3, op_type 4, attribute 5.
pub(crate) fn encode_node(node: &Node) -> Vec<u8> {
    let mut n = Vec::new();
    for i in &node.inputs {
        put_str(&mut n, 1, i);
    }
    for o in &node.outputs {
        put_str(&mut n, 2, o);
    }
    put_str(&mut n, 3, &node.name);
    put_str(&mut n, 4, &node.op);
    for (name, attr) in &node.attrs {
        put_msg(&mut n, 5, &encode_attr(name, attr));
    }
    n
}

impl ValueInfo {
    /// `ValueInfoProto { name 1, type 2: TypeProto { tensor_type 1: { elem_type 1, shape 2 } } }`.
    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut tensor_type = Vec::new();
        put_varint_field(&mut tensor_type, 1, self.dtype as u64);
        if let Some(dims) = &self.dims {
            let mut shape = Vec::new();
            for d in dims {
                let mut dim = Vec::new();
                match d {
                    Dim::Fixed(n) => put_varint_field(&mut dim, 1, *n as u64),
                    Dim::Named(s) => put_str(&mut dim, 2, s),
                }
                put_msg(&mut shape, 1, &dim);
            }
            put_msg(&mut tensor_type, 2, &shape);
        }
        let mut type_proto = Vec::new();
        put_msg(&mut type_proto, 1, &tensor_type);
        let mut m = Vec::new();
        put_str(&mut m, 1, &self.name);
        put_msg(&mut m, 2, &type_proto);
        m
    }
}

fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

fn put_key(buf: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(buf, (u64::from(field) << 3) | u64::from(wire));
}

fn put_varint_field(buf: &mut Vec<u8>, field: u32, v: u64) {
    put_key(buf, field, 0);
    put_varint(buf, v);
}

fn put_bytes(buf: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(buf, field, 2);
    put_varint(buf, bytes.len() as u64);
    buf.extend_from_slice(bytes);
}

fn put_str(buf: &mut Vec<u8>, field: u32, s: &str) {
    put_bytes(buf, field, s.as_bytes());
}

pub(crate) fn put_msg(buf: &mut Vec<u8>, field: u32, msg: &[u8]) {
    put_bytes(buf, field, msg);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_encode_as_protobuf_does() {
        let mut b = Vec::new();
        put_varint(&mut b, 1);
        put_varint(&mut b, 300);
        put_varint(&mut b, u64::MAX); // a negative int64 is ten bytes
        assert_eq!(&b[..3], &[0x01, 0xAC, 0x02]);
        assert_eq!(b.len(), 3 + 10);
    }

    #[test]
    fn fixing_the_batch_touches_only_free_first_dimensions() {
        let mut g = Graph::new();
        let x = g.input("x", DType::F32, &[Dim::Named("batch"), Dim::Fixed(2)]);
        g.node("Relu", &[&x], vec![], Some("y"));
        g.output("y", DType::F32, &[Dim::Named("batch"), Dim::Named("width")]);
        let bytes = g.to_model_bytes(13);
        let fixed = with_fixed_batch(&bytes, 1).expect("rewrites");
        assert!(
            !fixed.windows(5).any(|w| w == b"batch"),
            "both batch dims fixed"
        );
        assert!(
            fixed.windows(5).any(|w| w == b"width"),
            "a later free dim stays"
        );
        // Fixing it again changes nothing.
        assert_eq!(with_fixed_batch(&fixed, 1).expect("rewrites"), fixed);
        assert!(with_fixed_batch(&bytes[..bytes.len() - 3], 1).is_err());
    }

    #[test]
    fn a_model_starts_with_its_ir_version() {
        let mut g = Graph::new();
        let x = g.input("x", DType::F32, &[Dim::Named("batch"), Dim::Fixed(2)]);
        g.node("Relu", &[&x], vec![], Some("y"));
        g.output("y", DType::F32, &[Dim::Named("batch"), Dim::Fixed(2)]);
        let bytes = g.to_model_bytes(13);
        assert_eq!(&bytes[..2], &[0x08, 0x08]);
        assert!(bytes.windows(4).any(|w| w == b"Relu"));
    }
}
