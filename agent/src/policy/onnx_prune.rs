//! Drops the parts of an ONNX model that the agent never reads.
//!
//! An ML-Agents export (docs/design.md#6-policy-file-format) computes both the deterministic and the
//! sampled actions, and ONNX Runtime runs every node of a graph whatever
//! outputs a call asks for. An agent reads one pair, so
//! [`keep_outputs`] rewrites the model to those outputs and the nodes they
//! depend on (for the shipped policy this removes the sampling heads, a fifth
//! of a batch-1 inference). The file on disk is left as it is.
//!
//! The rewrite works on the protobuf wire format directly, touching only three
//! fields (`ModelProto.graph`, `GraphProto.node` and `GraphProto.output`, plus
//! the initializers nothing reads any more); every other byte is copied. Models
//! it does not understand (nodes with sub-graphs, unknown wire types) are
//! refused with a [`PruneError`], and the caller keeps the whole model.

use std::collections::HashSet;

/// Why a model was not pruned.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PruneError {
    #[error("malformed protobuf: {0}")]
    Malformed(&'static str),
    #[error("the model has no graph")]
    NoGraph,
    #[error("the graph has no output named {0}")]
    MissingOutput(String),
    #[error("node {0} has a sub-graph attribute, which may read values of the outer graph")]
    SubGraph(String),
}

// Field numbers of onnx.proto3 (ONNX IR version 3 and later).
const MODEL_GRAPH: u64 = 7;
const GRAPH_NODE: u64 = 1;
const GRAPH_INITIALIZER: u64 = 5;
const GRAPH_OUTPUT: u64 = 12;
const NODE_INPUT: u64 = 1;
const NODE_OUTPUT: u64 = 2;
const NODE_NAME: u64 = 3;
const NODE_ATTRIBUTE: u64 = 5;
const ATTRIBUTE_GRAPH: u64 = 6;
const ATTRIBUTE_GRAPHS: u64 = 11;
const TENSOR_NAME: u64 = 8;
const VALUE_INFO_NAME: u64 = 1;

const WIRE_VARINT: u64 = 0;
const WIRE_FIXED64: u64 = 1;
const WIRE_LEN: u64 = 2;
const WIRE_FIXED32: u64 = 5;

/// One field of a message: its number, wire type and the bytes that encode it
/// (tag included), so it can be copied out unchanged.
struct Field<'a> {
    number: u64,
    wire: u64,
    /// The whole field as it appears in the message.
    raw: &'a [u8],
    /// For length-delimited fields, the payload.
    payload: &'a [u8],
}

fn varint(bytes: &[u8], at: &mut usize) -> Result<u64, PruneError> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *bytes
            .get(*at)
            .ok_or(PruneError::Malformed("varint runs past the end"))?;
        *at += 1;
        value |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err(PruneError::Malformed("varint longer than 10 bytes"))
}

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn fields(bytes: &[u8]) -> Result<Vec<Field<'_>>, PruneError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let start = at;
        let tag = varint(bytes, &mut at)?;
        let (number, wire) = (tag >> 3, tag & 7);
        let payload_start;
        match wire {
            WIRE_VARINT => {
                varint(bytes, &mut at)?;
                payload_start = at;
            }
            WIRE_FIXED64 | WIRE_FIXED32 => {
                at += if wire == WIRE_FIXED64 { 8 } else { 4 };
                payload_start = at;
            }
            WIRE_LEN => {
                let len = usize::try_from(varint(bytes, &mut at)?)
                    .map_err(|_| PruneError::Malformed("length too large"))?;
                payload_start = at;
                at = at
                    .checked_add(len)
                    .ok_or(PruneError::Malformed("length too large"))?;
            }
            _ => return Err(PruneError::Malformed("unsupported wire type (groups)")),
        }
        if at > bytes.len() {
            return Err(PruneError::Malformed("field runs past the end"));
        }
        let payload = if wire == WIRE_LEN {
            &bytes[payload_start..at]
        } else {
            &[][..]
        };
        out.push(Field {
            number,
            wire,
            raw: &bytes[start..at],
            payload,
        });
    }
    Ok(out)
}

/// The strings of field `number` among a message's parsed fields.
fn strings<'a>(fields: &[Field<'a>], number: u64) -> Result<Vec<&'a str>, PruneError> {
    fields
        .iter()
        .filter(|f| f.number == number && f.wire == WIRE_LEN)
        .map(|f| {
            std::str::from_utf8(f.payload).map_err(|_| PruneError::Malformed("a name is not UTF-8"))
        })
        .collect()
}

/// The first string of field `number` of a message.
fn first_string(message: &[u8], number: u64) -> Result<Option<&str>, PruneError> {
    Ok(strings(&fields(message)?, number)?.into_iter().next())
}

fn put_len_field(out: &mut Vec<u8>, number: u64, payload: &[u8]) {
    put_varint(out, (number << 3) | WIRE_LEN);
    put_varint(out, payload.len() as u64);
    out.extend_from_slice(payload);
}

/// Rewrites `model` (a serialized `ModelProto`) so that its graph has only
/// `outputs` and the nodes and initializers they need.
pub fn keep_outputs(model: &[u8], outputs: &[&str]) -> Result<Vec<u8>, PruneError> {
    let model_fields = fields(model)?;
    let graph_at = model_fields
        .iter()
        .position(|f| f.number == MODEL_GRAPH && f.wire == WIRE_LEN)
        .ok_or(PruneError::NoGraph)?;
    let graph_fields = fields(model_fields[graph_at].payload)?;
    check_declared(&graph_fields, outputs)?;
    let (node_kept, needed) = needed_nodes(&graph_fields, outputs)?;
    let graph = kept_graph(&graph_fields, &node_kept, &needed, outputs)?;

    let mut out = Vec::with_capacity(model.len());
    for (k, field) in model_fields.iter().enumerate() {
        if k == graph_at {
            put_len_field(&mut out, MODEL_GRAPH, &graph);
        } else {
            out.extend_from_slice(field.raw);
        }
    }
    Ok(out)
}

/// Every name in `outputs` is a declared graph output.
fn check_declared(graph_fields: &[Field<'_>], outputs: &[&str]) -> Result<(), PruneError> {
    for &name in outputs {
        let declared = graph_fields
            .iter()
            .filter(|f| f.number == GRAPH_OUTPUT)
            .any(|f| first_string(f.payload, VALUE_INFO_NAME).ok().flatten() == Some(name));
        if !declared {
            return Err(PruneError::MissingOutput(name.to_string()));
        }
    }
    Ok(())
}

/// Which graph fields are nodes that `outputs` depend on (by field
/// position), and every value name those nodes read (with `outputs`).
fn needed_nodes<'a>(
    graph_fields: &[Field<'a>],
    outputs: &[&'a str],
) -> Result<(Vec<bool>, HashSet<&'a str>), PruneError> {
    // Nodes are topologically sorted (an ONNX requirement), so one backward
    // pass finds every node the kept outputs depend on.
    let mut needed: HashSet<&str> = outputs.iter().copied().collect();
    let mut node_kept = vec![false; graph_fields.len()];
    for (k, node) in graph_fields
        .iter()
        .enumerate()
        .rev()
        .filter(|(_, f)| f.number == GRAPH_NODE)
    {
        let node_fields = fields(node.payload)?;
        refuse_sub_graphs(&node_fields)?;
        if strings(&node_fields, NODE_OUTPUT)?
            .iter()
            .any(|o| needed.contains(o))
        {
            node_kept[k] = true;
            needed.extend(
                strings(&node_fields, NODE_INPUT)?
                    .into_iter()
                    .filter(|i| !i.is_empty()),
            );
        }
    }
    Ok((node_kept, needed))
}

/// A node with a sub-graph attribute may read values of the outer graph that
/// its inputs do not name: such models are not pruned.
fn refuse_sub_graphs(node_fields: &[Field<'_>]) -> Result<(), PruneError> {
    for attribute in node_fields.iter().filter(|f| f.number == NODE_ATTRIBUTE) {
        if fields(attribute.payload)?
            .iter()
            .any(|f| f.number == ATTRIBUTE_GRAPH || f.number == ATTRIBUTE_GRAPHS)
        {
            let name = strings(node_fields, NODE_NAME)?
                .first()
                .copied()
                .unwrap_or("(unnamed)");
            return Err(PruneError::SubGraph(name.to_string()));
        }
    }
    Ok(())
}

/// The graph's bytes with only the kept nodes, `outputs` and the needed
/// initializers; every other field copied as it is.
fn kept_graph(
    graph_fields: &[Field<'_>],
    node_kept: &[bool],
    needed: &HashSet<&str>,
    outputs: &[&str],
) -> Result<Vec<u8>, PruneError> {
    let mut graph = Vec::with_capacity(graph_fields.iter().map(|f| f.raw.len()).sum());
    for (k, field) in graph_fields.iter().enumerate() {
        let keep = match field.number {
            GRAPH_NODE => node_kept[k],
            GRAPH_OUTPUT => {
                first_string(field.payload, VALUE_INFO_NAME)?.is_some_and(|n| outputs.contains(&n))
            }
            // an initializer may also be a graph output; both sets are in `needed`
            GRAPH_INITIALIZER => {
                first_string(field.payload, TENSOR_NAME)?.is_some_and(|n| needed.contains(n))
            }
            _ => true,
        };
        if keep {
            graph.extend_from_slice(field.raw);
        }
    }
    Ok(graph)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string_field(number: u64, s: &str) -> Vec<u8> {
        let mut out = Vec::new();
        put_len_field(&mut out, number, s.as_bytes());
        out
    }

    fn node(name: &str, inputs: &[&str], outputs: &[&str]) -> Vec<u8> {
        let mut n = Vec::new();
        for i in inputs {
            n.extend(string_field(NODE_INPUT, i));
        }
        for o in outputs {
            n.extend(string_field(NODE_OUTPUT, o));
        }
        n.extend(string_field(NODE_NAME, name));
        n
    }

    /// a -> A -> b -> B -> out1; a -> C -> c -> D -> out2 (D also reads w2)
    fn model() -> Vec<u8> {
        let mut g = Vec::new();
        put_len_field(&mut g, GRAPH_NODE, &node("A", &["a", "w1"], &["b"]));
        put_len_field(&mut g, GRAPH_NODE, &node("C", &["a"], &["c"]));
        put_len_field(&mut g, GRAPH_NODE, &node("B", &["b"], &["out1"]));
        put_len_field(&mut g, GRAPH_NODE, &node("D", &["c", "w2", ""], &["out2"]));
        put_len_field(&mut g, GRAPH_INITIALIZER, &string_field(TENSOR_NAME, "w1"));
        put_len_field(&mut g, GRAPH_INITIALIZER, &string_field(TENSOR_NAME, "w2"));
        put_len_field(&mut g, 11, &string_field(VALUE_INFO_NAME, "a"));
        put_len_field(&mut g, GRAPH_OUTPUT, &string_field(VALUE_INFO_NAME, "out1"));
        put_len_field(&mut g, GRAPH_OUTPUT, &string_field(VALUE_INFO_NAME, "out2"));
        let mut m = Vec::new();
        put_varint(&mut m, 1 << 3); // ir_version
        put_varint(&mut m, 8);
        put_len_field(&mut m, MODEL_GRAPH, &g);
        put_len_field(&mut m, 2, b"producer");
        m
    }

    fn graph_of(model: &[u8]) -> Vec<u8> {
        fields(model)
            .unwrap()
            .into_iter()
            .find(|f| f.number == MODEL_GRAPH)
            .unwrap()
            .payload
            .to_vec()
    }

    fn node_names(model: &[u8]) -> Vec<String> {
        let g = graph_of(model);
        fields(&g)
            .unwrap()
            .iter()
            .filter(|f| f.number == GRAPH_NODE)
            .map(|f| {
                first_string(f.payload, NODE_NAME)
                    .unwrap()
                    .unwrap()
                    .to_string()
            })
            .collect()
    }

    fn names(model: &[u8], number: u64, name_field: u64) -> Vec<String> {
        let g = graph_of(model);
        fields(&g)
            .unwrap()
            .iter()
            .filter(|f| f.number == number)
            .map(|f| {
                first_string(f.payload, name_field)
                    .unwrap()
                    .unwrap()
                    .to_string()
            })
            .collect()
    }

    #[test]
    fn keeps_only_what_the_wanted_outputs_depend_on() {
        let m = model();
        let pruned = keep_outputs(&m, &["out2"]).unwrap();
        assert_eq!(node_names(&pruned), ["C", "D"]);
        assert_eq!(names(&pruned, GRAPH_OUTPUT, VALUE_INFO_NAME), ["out2"]);
        assert_eq!(names(&pruned, GRAPH_INITIALIZER, TENSOR_NAME), ["w2"]);
        assert_eq!(
            names(&pruned, 11, VALUE_INFO_NAME),
            ["a"],
            "inputs are kept"
        );
        // the fields around the graph are copied
        let top: Vec<u64> = fields(&pruned).unwrap().iter().map(|f| f.number).collect();
        assert_eq!(top, [1, MODEL_GRAPH, 2]);

        let both = keep_outputs(&m, &["out1", "out2"]).unwrap();
        assert_eq!(both, m, "keeping every output changes nothing");
    }

    #[test]
    fn refuses_what_it_cannot_prune_safely() {
        assert_eq!(
            keep_outputs(&model(), &["nope"]),
            Err(PruneError::MissingOutput("nope".into()))
        );
        assert!(matches!(
            keep_outputs(&[0xff], &["a"]),
            Err(PruneError::Malformed(_))
        ));
        assert_eq!(keep_outputs(&[], &["a"]), Err(PruneError::NoGraph));
        let mut m = model();
        m.truncate(m.len() - 3);
        assert!(keep_outputs(&m, &["out1"]).is_err());

        // a node with an If-style sub-graph attribute
        let mut attribute = Vec::new();
        put_len_field(&mut attribute, ATTRIBUTE_GRAPH, b"");
        let mut n = node("If", &["a"], &["out1"]);
        put_len_field(&mut n, NODE_ATTRIBUTE, &attribute);
        let mut g = Vec::new();
        put_len_field(&mut g, GRAPH_NODE, &n);
        put_len_field(&mut g, GRAPH_OUTPUT, &string_field(VALUE_INFO_NAME, "out1"));
        let mut m = Vec::new();
        put_len_field(&mut m, MODEL_GRAPH, &g);
        assert_eq!(
            keep_outputs(&m, &["out1"]),
            Err(PruneError::SubGraph("If".into()))
        );
    }
}
