//! The rigged, animated glTF 2.0 (`.glb`, or `.gltf` with a `.bin` beside it), built with
//! `gltf-json`. Y-up, metres, f32 — the only place these conversions happen.
//!
//! Nodes: the root segment's node carries the root's motion; one node per joint at its joint
//! point, child of the previous joint's node; `<segment>_end` leaves. One skin over all of
//! them, whose inverse bind matrices are computed from exactly the rest transforms written;
//! one animation, linear, one key per frame.

use super::rig::{NodeKind, Rig};
use crate::skeleton::{JointKind, Skeleton};
use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use nalgebra::{Isometry3, Matrix4, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// What to put in the file besides the rig and its animation.
#[derive(Debug, Clone, Copy)]
pub struct GltfOptions {
    /// A skinned mesh of one shape per bone, so that any viewer shows the rig.
    pub mesh: bool,
}

/// One piece of the binary buffer, kept in the form it was made in until it is written.
enum Piece {
    Floats(Vec<f32>),
    Bytes(Vec<u8>),
}

/// The binary buffer being filled, with its views. Its pieces are written out one after
/// the other (each at a multiple of four bytes) rather than copied into one block.
struct Bin {
    pieces: Vec<Piece>,
    len: usize,
    views: Vec<json::buffer::View>,
    /// Some float put in the buffer was NaN or infinite.
    non_finite: bool,
}

impl Bin {
    /// A view of `values` as little-endian f32, noting any that is not finite.
    fn floats(&mut self, values: Vec<f32>, target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        self.non_finite |= !values.iter().all(|v| v.is_finite());
        let len = 4 * values.len();
        self.view(Piece::Floats(values), len, target)
    }

    fn bytes(&mut self, bytes: Vec<u8>, target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        let len = bytes.len();
        self.view(Piece::Bytes(bytes), len, target)
    }

    fn view(
        &mut self,
        piece: Piece,
        len: usize,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::buffer::View> {
        let offset = self.len.next_multiple_of(4);
        self.len = offset + len;
        self.pieces.push(piece);
        self.views.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(len),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        });
        json::Index::new(self.views.len() as u32 - 1)
    }

    /// Writes the buffer: every piece at its offset, zeros between them and at the end up to
    /// a multiple of four bytes.
    fn write_to(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        let mut written = 0usize;
        let mut bytes = Vec::with_capacity(1 << 16);
        for piece in &self.pieces {
            let pad = written.next_multiple_of(4) - written;
            out.write_all(&[0u8; 3][..pad])?;
            written += pad;
            match piece {
                Piece::Bytes(b) => {
                    out.write_all(b)?;
                    written += b.len();
                }
                Piece::Floats(v) => {
                    for chunk in v.chunks(1 << 14) {
                        bytes.clear();
                        bytes.extend(chunk.iter().flat_map(|x| x.to_le_bytes()));
                        out.write_all(&bytes)?;
                    }
                    written += 4 * v.len();
                }
            }
        }
        out.write_all(&[0u8; 3][..written.next_multiple_of(4) - written])
    }
}

fn accessor(
    view: json::Index<json::buffer::View>,
    count: usize,
    component: json::accessor::ComponentType,
    kind: json::accessor::Type,
    bounds: Option<(Vec<f32>, Vec<f32>)>,
) -> json::Accessor {
    let (min, max) = match bounds {
        Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
        None => (None, None),
    };
    json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: None,
        extras: Default::default(),
        type_: Valid(kind),
        min,
        max,
        name: None,
        normalized: false,
        sparse: None,
    }
}

/// Component-wise bounds of `dim`-vectors stored flat in `v`.
fn bounds(v: &[f32], dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; dim];
    let mut hi = vec![f32::NEG_INFINITY; dim];
    for chunk in v.chunks(dim) {
        for k in 0..dim {
            lo[k] = lo[k].min(chunk[k]);
            hi[k] = hi[k].max(chunk[k]);
        }
    }
    (lo, hi)
}

/// A rest transform as glTF stores it: f32 translation and unit rotation.
#[derive(Clone, Copy)]
struct Trs {
    t: [f32; 3],
    r: [f32; 4],
}

fn to_trs(iso: &Isometry3<f64>) -> Trs {
    let t = iso.translation.vector;
    let q = iso.rotation;
    let mut r = [q.i as f32, q.j as f32, q.k as f32, q.w as f32];
    let n = r.iter().map(|x| x * x).sum::<f32>().sqrt();
    r.iter_mut().for_each(|x| *x /= n);
    Trs { t: [t.x as f32, t.y as f32, t.z as f32], r }
}

/// The transform a reader rebuilds from the f32 values written.
fn from_trs(trs: &Trs) -> Isometry3<f64> {
    let [x, y, z, w] = trs.r.map(f64::from);
    Isometry3::from_parts(
        Translation3::new(trs.t[0] as f64, trs.t[1] as f64, trs.t[2] as f64),
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
    )
}

/// An octahedral bone from the node origin along +Y, `length` long (as Blender draws bones).
fn bone_shape(length: f64) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let l = length.max(0.02);
    let (w, h) = (0.08 * l, 0.15 * l);
    let v = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(w, h, w),
        Vector3::new(w, h, -w),
        Vector3::new(-w, h, -w),
        Vector3::new(-w, h, w),
        Vector3::new(0.0, l, 0.0),
    ];
    let f = vec![[0, 2, 1], [0, 3, 2], [0, 4, 3], [0, 1, 4], [5, 1, 2], [5, 2, 3], [5, 3, 4], [5, 4, 1]];
    (v, f)
}

/// Builds the document and its binary buffer. `uri` names the buffer file for `.gltf`
/// output (`None` for `.glb`, where it is embedded).
/// Fails rather than return a buffer or JSON holding a non-finite number.
fn build(sk: &Skeleton, rig: &Rig, opts: GltfOptions, uri: Option<String>) -> std::io::Result<(json::Root, Bin)> {
    let nf = sk.frame_count;
    let nn = rig.nodes.len();
    let mut bin = Bin { pieces: Vec::new(), len: 0, views: Vec::new(), non_finite: false };
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(format!("kinsynth {}", env!("CARGO_PKG_VERSION"))),
            version: "2.0".into(),
            ..Default::default()
        },
        ..Default::default()
    };

    // Rest pose: the reference frame, as written in f32; the global rest transforms (and so
    // the inverse bind matrices) are rebuilt from those very values.
    let rest_local = rig.local(sk.reference_frame);
    let rest_trs: Vec<Trs> = rest_local.iter().map(to_trs).collect();
    let mut rest_global: Vec<Isometry3<f64>> = Vec::with_capacity(nn);
    for (i, n) in rig.nodes.iter().enumerate() {
        let local = from_trs(&rest_trs[i]);
        rest_global.push(match n.parent {
            Some(p) => rest_global[p] * local,
            None => local,
        });
    }
    let mut children: Vec<Vec<json::Index<json::Node>>> = vec![Vec::new(); nn];
    for (i, n) in rig.nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            children[p].push(json::Index::new(i as u32));
        }
    }
    for (i, n) in rig.nodes.iter().enumerate() {
        root.nodes.push(json::Node {
            name: Some(n.name.clone()),
            translation: Some(rest_trs[i].t),
            rotation: Some(json::scene::UnitQuaternion(rest_trs[i].r)),
            children: if children[i].is_empty() { None } else { Some(children[i].clone()) },
            ..Default::default()
        });
    }

    // Animation: times, the root's and every free joint's translation, every root and joint
    // node's rotation.
    let times: Vec<f32> = (0..nf).map(|f| (f as f64 / sk.frame_rate) as f32).collect();
    // A fixed joint's node does not animate: it keeps its rest rotation.
    let animated: Vec<usize> = (0..nn)
        .filter(|&i| match rig.nodes[i].kind {
            NodeKind::End(_) => false,
            NodeKind::Joint(j) => !matches!(sk.joints[j].kind, JointKind::Fixed { .. }),
            _ => true,
        })
        .collect();
    // A free joint's node slides against its parent node as the root does against the world.
    let sliding: Vec<usize> = (0..nn)
        .filter(|&i| match rig.nodes[i].kind {
            NodeKind::Root => true,
            NodeKind::Joint(j) => matches!(sk.joints[j].kind, JointKind::Free),
            NodeKind::End(_) => false,
        })
        .collect();
    // Keys are computed in parallel chunks of frames, each into its own part of every
    // channel's buffer.
    let (na, nt) = (animated.len(), sliding.len());
    let mut rotations: Vec<Vec<f32>> = vec![vec![0.0; 4 * nf]; na];
    let mut translations: Vec<Vec<f32>> = vec![vec![0.0; 3 * nf]; nt];
    {
        let chunk = super::FRAME_CHUNK;
        type Part<'a> = (Vec<&'a mut [f32]>, Vec<&'a mut [f32]>);
        let mut parts: Vec<Part> =
            (0..nf.div_ceil(chunk)).map(|_| (Vec::with_capacity(na), Vec::with_capacity(nt))).collect();
        for r in &mut rotations {
            for (part, slice) in parts.iter_mut().zip(r.chunks_mut(4 * chunk)) {
                part.0.push(slice);
            }
        }
        for t in &mut translations {
            for (part, slice) in parts.iter_mut().zip(t.chunks_mut(3 * chunk)) {
                part.1.push(slice);
            }
        }
        parts.into_par_iter().enumerate().for_each(|(c, (mut rot, mut trans))| {
            for (k, f) in (c * chunk..((c + 1) * chunk).min(nf)).enumerate() {
                let local = rig.local(f);
                for (out, &i) in trans.iter_mut().zip(&sliding) {
                    let t = local[i].translation.vector;
                    out[3 * k..3 * k + 3].copy_from_slice(&[t.x as f32, t.y as f32, t.z as f32]);
                }
                for (out, &i) in rot.iter_mut().zip(&animated) {
                    out[4 * k..4 * k + 4].copy_from_slice(&to_trs(&local[i]).r);
                }
            }
        });
    }
    // Neighbouring keys on the same side of the quaternion double cover.
    for out in &mut rotations {
        for f in 1..nf {
            let (prev, this) = out[4 * (f - 1)..4 * f + 4].split_at_mut(4);
            if prev.iter().zip(this.iter()).map(|(a, b)| a * b).sum::<f32>() < 0.0 {
                this.iter_mut().for_each(|x| *x = -*x);
            }
        }
    }
    use json::accessor::{ComponentType as C, Type as T};
    let time_bounds = bounds(&times, 1);
    let time_view = bin.floats(times, None);
    root.accessors.push(accessor(time_view, nf, C::F32, T::Scalar, Some(time_bounds)));
    let time_acc = json::Index::new(root.accessors.len() as u32 - 1);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut channel = |root: &mut json::Root, bin: &mut Bin, node: usize, data: Vec<f32>, kind: T, path| {
        let view = bin.floats(data, None);
        root.accessors.push(accessor(view, nf, C::F32, kind, None));
        samplers.push(json::animation::Sampler {
            input: time_acc,
            output: json::Index::new(root.accessors.len() as u32 - 1),
            interpolation: Valid(json::animation::Interpolation::Linear),
            extensions: None,
            extras: Default::default(),
        });
        channels.push(json::animation::Channel {
            sampler: json::Index::new(samplers.len() as u32 - 1),
            target: json::animation::Target {
                node: json::Index::new(node as u32),
                path: Valid(path),
                extensions: None,
                extras: Default::default(),
            },
            extensions: None,
            extras: Default::default(),
        });
    };
    for (&i, t) in sliding.iter().zip(translations) {
        channel(&mut root, &mut bin, i, t, T::Vec3, json::animation::Property::Translation);
    }
    for (&i, r) in animated.iter().zip(rotations) {
        channel(&mut root, &mut bin, i, r, T::Vec4, json::animation::Property::Rotation);
    }
    root.animations.push(json::Animation {
        name: Some("motion".into()),
        channels,
        samplers,
        extensions: None,
        extras: Default::default(),
    });

    // One skin over all rig nodes.
    let ibm: Vec<f32> = rest_global
        .iter()
        .flat_map(|g| {
            let m: Matrix4<f64> = g.inverse().to_homogeneous();
            m.as_slice().iter().map(|&x| x as f32).collect::<Vec<f32>>()
        })
        .collect();
    let ibm_view = bin.floats(ibm, None);
    root.accessors.push(accessor(ibm_view, nn, C::F32, T::Mat4, None));
    root.skins.push(json::Skin {
        inverse_bind_matrices: Some(json::Index::new(root.accessors.len() as u32 - 1)),
        joints: (0..nn as u32).map(json::Index::new).collect(),
        skeleton: Some(json::Index::new(0)),
        name: Some("skeleton".into()),
        extensions: None,
        extras: Default::default(),
    });
    let mut scene_nodes = vec![json::Index::new(0)];

    if opts.mesh {
        let (mut pos, mut joints, mut weights, mut idx) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (i, n) in rig.nodes.iter().enumerate() {
            if matches!(n.kind, NodeKind::End(_)) {
                continue;
            }
            let (verts, faces) = bone_shape(n.length);
            let base = (pos.len() / 3) as u32;
            for v in verts {
                let p = rest_global[i] * Point3::from(v);
                pos.extend([p.x as f32, p.y as f32, p.z as f32]);
                joints.extend([i as u16, 0, 0, 0]);
                weights.extend([1.0f32, 0.0, 0.0, 0.0]);
            }
            for f in faces {
                idx.extend(f.map(|k| k + base));
            }
        }
        let count = pos.len() / 3;
        let mut attributes = BTreeMap::new();
        let pos_bounds = bounds(&pos, 3);
        let view = bin.floats(pos, Some(json::buffer::Target::ArrayBuffer));
        root.accessors.push(accessor(view, count, C::F32, T::Vec3, Some(pos_bounds)));
        attributes.insert(Valid(json::mesh::Semantic::Positions), json::Index::new(root.accessors.len() as u32 - 1));
        let joint_bytes: Vec<u8> = joints.iter().flat_map(|j| j.to_le_bytes()).collect();
        let view = bin.bytes(joint_bytes, Some(json::buffer::Target::ArrayBuffer));
        root.accessors.push(accessor(view, count, C::U16, T::Vec4, None));
        attributes.insert(Valid(json::mesh::Semantic::Joints(0)), json::Index::new(root.accessors.len() as u32 - 1));
        let view = bin.floats(weights, Some(json::buffer::Target::ArrayBuffer));
        root.accessors.push(accessor(view, count, C::F32, T::Vec4, None));
        attributes.insert(Valid(json::mesh::Semantic::Weights(0)), json::Index::new(root.accessors.len() as u32 - 1));
        let idx_bytes: Vec<u8> = idx.iter().flat_map(|i| i.to_le_bytes()).collect();
        let count_idx = idx.len();
        let view = bin.bytes(idx_bytes, Some(json::buffer::Target::ElementArrayBuffer));
        root.accessors.push(accessor(view, count_idx, C::U32, T::Scalar, None));
        let indices = Some(json::Index::new(root.accessors.len() as u32 - 1));
        root.meshes.push(json::Mesh {
            name: Some("bones".into()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                indices,
                material: None,
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
                extensions: None,
                extras: Default::default(),
            }],
            weights: None,
            extensions: None,
            extras: Default::default(),
        });
        root.nodes.push(json::Node {
            name: Some("bones".into()),
            mesh: Some(json::Index::new(0)),
            skin: Some(json::Index::new(0)),
            ..Default::default()
        });
        scene_nodes.push(json::Index::new(root.nodes.len() as u32 - 1));
    }
    root.scenes.push(json::Scene {
        name: Some("kinsynth".into()),
        nodes: scene_nodes,
        extensions: None,
        extras: Default::default(),
    });
    root.scene = Some(json::Index::new(0));
    root.buffers.push(json::Buffer {
        byte_length: USize64::from(bin.len.next_multiple_of(4)),
        name: None,
        uri,
        extensions: None,
        extras: Default::default(),
    });
    root.buffer_views = std::mem::take(&mut bin.views);
    if bin.non_finite {
        return Err(super::finite::non_finite_error("glTF buffer"));
    }
    super::finite::check_serialized(&root, "glTF")?;
    Ok((root, bin))
}

/// Writes a `.glb`: the JSON chunk and the buffer in one file (the layout of
/// `gltf::binary::Glb`, with the buffer streamed rather than copied).
pub fn write_glb(sk: &Skeleton, rig: &Rig, opts: GltfOptions, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let (root, bin) = build(sk, rig, opts, None)?;
    let json = json::serialize::to_vec(&root).map_err(std::io::Error::other)?;
    let json_len = json.len().next_multiple_of(4);
    let bin_len = bin.len.next_multiple_of(4);
    let total = 12 + 8 + json_len + 8 + bin_len;
    let too_big = || std::io::Error::other("the glTF would be over 4 GB, more than a .glb can hold");
    let u32_of = |n: usize| u32::try_from(n).map_err(|_| too_big());
    out.write_all(b"glTF")?;
    out.write_all(&2u32.to_le_bytes())?;
    out.write_all(&u32_of(total)?.to_le_bytes())?;
    out.write_all(&u32_of(json_len)?.to_le_bytes())?;
    out.write_all(b"JSON")?;
    out.write_all(&json)?;
    out.write_all(&b"   "[..json_len - json.len()])?;
    out.write_all(&u32_of(bin_len)?.to_le_bytes())?;
    out.write_all(b"BIN\0")?;
    bin.write_to(out)
}

/// The `.gltf` JSON (whose buffer is `bin_name`) and the `.bin` content.
pub fn gltf_and_bin(
    sk: &Skeleton,
    rig: &Rig,
    opts: GltfOptions,
    bin_name: &str,
) -> std::io::Result<(Vec<u8>, Vec<u8>)> {
    let (root, bin) = build(sk, rig, opts, Some(bin_name.to_owned()))?;
    let json = json::serialize::to_vec_pretty(&root).map_err(std::io::Error::other)?;
    let mut data = Vec::with_capacity(bin.len.next_multiple_of(4));
    bin.write_to(&mut data)?;
    Ok((json, data))
}
