//! A window of past measured frames per point, for windowed estimators.
//!
//! Each point keeps its own last `capacity` measurements (sample, odometry pose,
//! feature), so a point that was occluded keeps its older frames: the window is the last
//! `n_pc` *measured* frames, contiguous or not. Relative transforms
//! `H_C(tj)/C(t)` to the current odometry pose are computed once per distinct past
//! sample and shared by the points that hold that sample. Nothing is allocated after
//! construction.
//!
//! # Fast path
//!
//! Closed forms that only need the rotation, `T` and the past pixels use
//! [`FrameWindow::update_shared`] and [`FrameWindow::aligned`] instead of
//! [`FrameWindow::update_relative`]: the window also keeps, as a structure of arrays, the
//! poses of the last `capacity` samples at which any point was measured, and computes their
//! transforms to the current pose once per sample for all points, in a loop the compiler
//! vectorises. A point whose last `n` frames are exactly the last `n` of those samples (the
//! common case: no occlusion in the last `n` samples) reads them as contiguous slices,
//! oldest first, with its pixels alongside; other points fall back to
//! [`FrameWindow::frames`]. The arithmetic is the same as [`CameraToWorld::relative_to`]
//! followed by [`crate::pose::RelativePose::inverse_translation`], bit for bit.

use nalgebra::{Matrix3, Vector3};

use crate::camera::Pixel;
use crate::pose::CameraToWorld;

/// One stored measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowFrame {
    /// Sample index of the measurement.
    pub sample: usize,
    /// Odometry pose `H_O/C(t_j)`.
    pub pose: CameraToWorld,
    /// Measured feature, px.
    pub pixel: Pixel,
}

/// A past frame seen from the current one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativeFrame {
    /// Sample index `j` of the past frame.
    pub sample: usize,
    /// Rotation block of `H_C(tj)/C(t)`; `H^ab` of eqs. 11-24 is `rotation[(a-1, b-1)]`.
    pub rotation: Matrix3<f64>,
    /// `T = -R^T t` of `H_C(tj)/C(t)` (`vsloss_core::model`, finding 2), m.
    pub t: Vector3<f64>,
    /// The feature measured at `t_j`, px.
    pub pixel: Pixel,
}

#[derive(Debug, Clone)]
struct Ring {
    buf: Vec<WindowFrame>,
    next: usize,
    len: usize,
}

/// Number of pose components kept per shared frame: the rotation row-major, then the
/// translation.
const POSE_COMPONENTS: usize = 12;

/// The last frames of one point, aligned with the shared transforms: every slice has the
/// same length `n`, oldest frame first, newest last.
#[derive(Debug, Clone, Copy)]
pub struct AlignedFrames<'a> {
    /// `rotation[3 * a + b][j]` is `H^(a+1)(b+1)` of `H_C(tj)/C(t)` for frame `j`.
    pub rotation: [&'a [f64]; 9],
    /// `t[c][j]`: component `c` of `T = -R^T t` of frame `j`, m.
    pub t: [&'a [f64]; 3],
    /// The point's measured `X` at frame `j`, px.
    pub x: &'a [f64],
    /// The point's measured `Y` at frame `j`, px.
    pub y: &'a [f64],
}

impl AlignedFrames<'_> {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The same frames with every slice cut to [`AlignedFrames::len`] here, so that a loop
    /// over `0..len` that this is inlined into has no bounds checks and vectorises.
    #[inline(always)]
    pub fn cut(&self) -> Self {
        let n = self.len();
        let [h00, h01, h02, h10, h11, h12, h20, h21, h22] = self.rotation;
        AlignedFrames {
            rotation: [
                &h00[..n],
                &h01[..n],
                &h02[..n],
                &h10[..n],
                &h11[..n],
                &h12[..n],
                &h20[..n],
                &h21[..n],
                &h22[..n],
            ],
            t: [&self.t[0][..n], &self.t[1][..n], &self.t[2][..n]],
            x: self.x,
            y: &self.y[..n],
        }
    }
}

/// Per-point windows of measured frames.
#[derive(Debug, Clone)]
pub struct FrameWindow {
    capacity: usize,
    rings: Vec<Ring>,
    relative: Vec<Vec<RelativeFrame>>,
    /// Per point, mirrored rings (`2 capacity` slots: slot `s` is also written at
    /// `s + capacity`) so that a window is one contiguous slice: pixels and the shared
    /// sequence number of each frame.
    px: Vec<f64>,
    py: Vec<f64>,
    seq: Vec<u64>,
    /// Shared ring of the poses of the samples at which any point was measured: component
    /// `c` of slot `s` at `c * 2 capacity + s` (mirrored), then `LANES` slots of padding
    /// so that `relative_soa` may read whole lanes past the window.
    poses: Vec<f64>,
    shared_next: usize,
    shared_len: usize,
    /// Number of shared pushes so far (the next sequence number).
    shared_count: u64,
    /// Transforms of the shared frames to the pose of the last `update_shared`: component
    /// `c` of frame `j` (oldest first) at `c * rel_stride + j`.
    shared_rel: Vec<f64>,
    /// `capacity` rounded up to whole lanes of `relative_soa`.
    rel_stride: usize,
    /// Frames held in `shared_rel`.
    shared_rel_len: usize,
}

impl FrameWindow {
    /// A window of `capacity >= 1` frames for each of `n_points` points.
    pub fn new(n_points: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let rel_stride = capacity.div_ceil(LANES) * LANES;
        let empty = WindowFrame { sample: 0, pose: CameraToWorld::identity(), pixel: Pixel::default() };
        FrameWindow {
            capacity,
            rings: (0..n_points).map(|_| Ring { buf: vec![empty; capacity], next: 0, len: 0 }).collect(),
            relative: (0..n_points).map(|_| Vec::with_capacity(capacity)).collect(),
            px: vec![0.0; n_points * 2 * capacity],
            py: vec![0.0; n_points * 2 * capacity],
            seq: vec![0; n_points * 2 * capacity],
            poses: vec![0.0; POSE_COMPONENTS * 2 * capacity + LANES],
            shared_next: 0,
            shared_len: 0,
            shared_count: 0,
            shared_rel: vec![0.0; POSE_COMPONENTS * rel_stride],
            rel_stride,
            shared_rel_len: 0,
        }
    }

    /// Frames kept per point.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of points.
    pub fn n_points(&self) -> usize {
        self.rings.len()
    }

    /// Frames currently held for `point`.
    pub fn len(&self, point: usize) -> usize {
        self.rings[point].len
    }

    /// Whether `point` holds no frame.
    pub fn is_empty(&self, point: usize) -> bool {
        self.rings[point].len == 0
    }

    /// Stores the measured features of a sample (unmeasured points are skipped).
    pub fn push(&mut self, sample: usize, pose: &CameraToWorld, features: &[Option<Pixel>]) {
        let cap = self.capacity;
        let seq = self.shared_count;
        let mut any = false;
        for (i, (ring, f)) in self.rings.iter_mut().zip(features).enumerate() {
            if let Some(pixel) = f {
                any = true;
                ring.buf[ring.next] = WindowFrame { sample, pose: *pose, pixel: *pixel };
                let base = i * 2 * cap;
                for slot in [base + ring.next, base + ring.next + cap] {
                    self.px[slot] = pixel.x;
                    self.py[slot] = pixel.y;
                    self.seq[slot] = seq;
                }
                ring.next = if ring.next + 1 == cap { 0 } else { ring.next + 1 };
                ring.len = (ring.len + 1).min(cap);
            }
        }
        if any {
            let r = &pose.rotation;
            let comps = [
                r[(0, 0)],
                r[(0, 1)],
                r[(0, 2)],
                r[(1, 0)],
                r[(1, 1)],
                r[(1, 2)],
                r[(2, 0)],
                r[(2, 1)],
                r[(2, 2)],
                pose.translation.x,
                pose.translation.y,
                pose.translation.z,
            ];
            for (c, v) in comps.into_iter().enumerate() {
                self.poses[c * 2 * cap + self.shared_next] = v;
                self.poses[c * 2 * cap + self.shared_next + cap] = v;
            }
            self.shared_next = if self.shared_next + 1 == cap { 0 } else { self.shared_next + 1 };
            self.shared_len = (self.shared_len + 1).min(cap);
            self.shared_count += 1;
        }
    }

    /// Computes the transforms `H_C(tj)/C(t)` from the shared frames (the last `capacity`
    /// samples at which any point was measured) to `current`, once for all points; read
    /// them with [`FrameWindow::aligned`].
    pub fn update_shared(&mut self, current: &CameraToWorld) {
        let cap = self.capacity;
        let n = self.shared_len;
        self.shared_rel_len = n;
        let start = self.shared_next + cap - n;
        let stride = self.rel_stride;
        // Whole lanes: at most `LANES - 1` frames past the window, inside the padding.
        let n_lanes = n.div_ceil(LANES) * LANES;
        let src: [&[f64]; POSE_COMPONENTS] = std::array::from_fn(|c| &self.poses[c * 2 * cap + start..][..n_lanes]);
        let mut chunks = self.shared_rel.chunks_exact_mut(stride);
        let dst: [&mut [f64]; POSE_COMPONENTS] = std::array::from_fn(|_| match chunks.next() {
            Some(chunk) => &mut chunk[..n_lanes],
            None => unreachable!("shared_rel holds POSE_COMPONENTS chunks"),
        });
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { relative_soa_avx2(&src, current, dst) };
            return;
        }
        relative_soa(&src, current, dst);
    }

    /// The last `n` frames of `point` seen from the pose of the last
    /// [`FrameWindow::update_shared`], if they are the last `n` shared frames (else `None`:
    /// use [`FrameWindow::frames`]). `n` must not exceed the capacity.
    #[inline]
    pub fn aligned(&self, point: usize, n: usize) -> Option<AlignedFrames<'_>> {
        let cap = self.capacity;
        let ring = &self.rings[point];
        if n == 0 || n > ring.len || n > self.shared_rel_len {
            return None;
        }
        let base = point * 2 * cap;
        let end = base + ring.next + cap;
        if self.seq[end - n] + n as u64 != self.shared_count {
            return None;
        }
        let rel = |c: usize| &self.shared_rel[c * self.rel_stride + self.shared_rel_len - n..][..n];
        Some(AlignedFrames {
            rotation: std::array::from_fn(rel),
            t: [rel(9), rel(10), rel(11)],
            x: &self.px[end - n..end],
            y: &self.py[end - n..end],
        })
    }

    /// The last `n` frames of `point`, newest first, each seen from `current` (its
    /// transform computed from its own pose; the path for frames that are not aligned).
    pub fn relative_to<'a>(
        &'a self,
        point: usize,
        n: usize,
        current: &'a CameraToWorld,
    ) -> impl Iterator<Item = RelativeFrame> + 'a {
        self.frames(point).take(n).map(move |frame| relative_frame(frame, current))
    }

    /// The frames of `point`, newest first.
    pub fn frames(&self, point: usize) -> impl Iterator<Item = &WindowFrame> + '_ {
        let ring = &self.rings[point];
        let cap = self.capacity;
        (0..ring.len).map(move |i| &ring.buf[(ring.next + cap - 1 - i) % cap])
    }

    /// Computes, for every point, its frames seen from `current` (newest first); read them
    /// back with [`FrameWindow::relative`]. In the common case every point holds the same
    /// samples, and points after the first reuse the first point's transforms.
    pub fn update_relative(&mut self, current: &CameraToWorld) {
        let cap = self.capacity;
        let Some((first, rest)) = self.relative.split_first_mut() else {
            return;
        };
        first.clear();
        let ring0 = &self.rings[0];
        for i in 0..ring0.len {
            first.push(relative_frame(&ring0.buf[(ring0.next + cap - 1 - i) % cap], current));
        }
        for (out, ring) in rest.iter_mut().zip(&self.rings[1..]) {
            out.clear();
            for i in 0..ring.len {
                let frame = &ring.buf[(ring.next + cap - 1 - i) % cap];
                let shared = first.get(i).filter(|r| r.sample == frame.sample);
                out.push(match shared {
                    Some(r) => RelativeFrame { pixel: frame.pixel, ..*r },
                    None => relative_frame(frame, current),
                });
            }
        }
    }

    /// The frames of `point` seen from the pose given to the last
    /// [`FrameWindow::update_relative`], newest first.
    pub fn relative(&self, point: usize) -> &[RelativeFrame] {
        &self.relative[point]
    }

    /// Forgets every frame.
    pub fn clear(&mut self) {
        for r in &mut self.rings {
            r.len = 0;
            r.next = 0;
        }
        for r in &mut self.relative {
            r.clear();
        }
        self.shared_next = 0;
        self.shared_len = 0;
        self.shared_rel_len = 0;
        // Sequence numbers keep increasing, so no stale frame can look aligned.
    }
}

/// Frames transformed together by [`relative_soa`]: one AVX2 register of `f64`.
const LANES: usize = 4;

/// `LANES` consecutive values of one component.
type Lane = [f64; LANES];

/// The rotation (row-major) and translation of the current pose.
struct Current {
    q: [f64; 9],
    c: [f64; 3],
}

/// `a * b + c * d + e * f`, lane by lane, summed left to right.
#[inline(always)]
fn dot3(a: &Lane, b: &Lane, c: &Lane, d: &Lane, e: &Lane, f: &Lane) -> Lane {
    std::array::from_fn(|l| a[l] * b[l] + c[l] * d[l] + e[l] * f[l])
}

/// `a * x + b * y + c * z` with scalar `x, y, z`, lane by lane, summed left to right.
#[inline(always)]
fn dot3s(a: &Lane, x: f64, b: &Lane, y: f64, c: &Lane, z: f64) -> Lane {
    std::array::from_fn(|l| a[l] * x + b[l] * y + c[l] * z)
}

/// The transforms of `LANES` frames: `r` holds their components as in
/// `FrameWindow::poses`, the result as in `FrameWindow::shared_rel`.
#[inline(always)]
fn relative_lanes(r: &[Lane; POSE_COMPONENTS], cur: &Current) -> [Lane; POSE_COMPONENTS] {
    let [q00, q01, q02, q10, q11, q12, q20, q21, q22] = cur.q;
    let [cx, cy, cz] = cur.c;
    // rt = R_j^T: rt[a][k] = R_j[k][a].
    let [a00, a10, a20, a01, a11, a21, a02, a12, a22, tx, ty, tz] = r;
    // rel = rt * R_t.
    let m00 = dot3s(a00, q00, a01, q10, a02, q20);
    let m01 = dot3s(a00, q01, a01, q11, a02, q21);
    let m02 = dot3s(a00, q02, a01, q12, a02, q22);
    let m10 = dot3s(a10, q00, a11, q10, a12, q20);
    let m11 = dot3s(a10, q01, a11, q11, a12, q21);
    let m12 = dot3s(a10, q02, a11, q12, a12, q22);
    let m20 = dot3s(a20, q00, a21, q10, a22, q20);
    let m21 = dot3s(a20, q01, a21, q11, a22, q21);
    let m22 = dot3s(a20, q02, a21, q12, a22, q22);
    // translation = rt * (t_t - t_j).
    let d0: Lane = std::array::from_fn(|l| cx - tx[l]);
    let d1: Lane = std::array::from_fn(|l| cy - ty[l]);
    let d2: Lane = std::array::from_fn(|l| cz - tz[l]);
    let u0 = dot3(a00, &d0, a01, &d1, a02, &d2);
    let u1 = dot3(a10, &d0, a11, &d1, a12, &d2);
    let u2 = dot3(a20, &d0, a21, &d1, a22, &d2);
    // T = -(rel^T translation).
    let o0 = dot3(&m00, &u0, &m10, &u1, &m20, &u2).map(|v| -v);
    let o1 = dot3(&m01, &u0, &m11, &u1, &m21, &u2).map(|v| -v);
    let o2 = dot3(&m02, &u0, &m12, &u1, &m22, &u2).map(|v| -v);
    [m00, m01, m02, m10, m11, m12, m20, m21, m22, o0, o1, o2]
}

/// `H_C(tj)/C(t)` for every frame `j` of `src` (components as in `FrameWindow::poses`) to
/// `current`, into `dst` (rotation row-major, then `T`), with the operation order of
/// `relative_to` and `inverse_translation`. Frames go `LANES` at a time, each lane with
/// the scalar operations, so the result does not depend on the vector width; the slices
/// are a whole number of lanes long (the frames past the window compute values nobody
/// reads).
#[inline(always)]
fn relative_soa(src: &[&[f64]; POSE_COMPONENTS], current: &CameraToWorld, mut dst: [&mut [f64]; POSE_COMPONENTS]) {
    let n = dst[0].len();
    debug_assert!(n.is_multiple_of(LANES) && src.iter().all(|s| s.len() == n));
    let q = &current.rotation;
    let cur = Current {
        q: [q[(0, 0)], q[(0, 1)], q[(0, 2)], q[(1, 0)], q[(1, 1)], q[(1, 2)], q[(2, 0)], q[(2, 1)], q[(2, 2)]],
        c: [current.translation.x, current.translation.y, current.translation.z],
    };
    let blocks = n / LANES;
    let mut src_lanes: [&[Lane]; POSE_COMPONENTS] = [&[]; POSE_COMPONENTS];
    for (l, s) in src_lanes.iter_mut().zip(src) {
        *l = &s.as_chunks::<LANES>().0[..blocks];
    }
    let mut dst_lanes: [&mut [Lane]; POSE_COMPONENTS] = Default::default();
    for (l, d) in dst_lanes.iter_mut().zip(dst.iter_mut()) {
        *l = &mut d.as_chunks_mut::<LANES>().0[..blocks];
    }
    for b in 0..blocks {
        let mut r = [[0.0; LANES]; POSE_COMPONENTS];
        for (lane, s) in r.iter_mut().zip(&src_lanes) {
            *lane = s[b];
        }
        let out = relative_lanes(&r, &cur);
        for (d, lane) in dst_lanes.iter_mut().zip(out) {
            d[b] = lane;
        }
    }
}

/// [`relative_soa`] compiled for AVX2 (without FMA, so every operation rounds as in the
/// scalar code).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn relative_soa_avx2(src: &[&[f64]; POSE_COMPONENTS], current: &CameraToWorld, dst: [&mut [f64]; POSE_COMPONENTS]) {
    relative_soa(src, current, dst)
}

#[inline]
fn relative_frame(frame: &WindowFrame, current: &CameraToWorld) -> RelativeFrame {
    let rel = frame.pose.relative_to(current);
    RelativeFrame { sample: frame.sample, rotation: rel.rotation, t: rel.inverse_translation(), pixel: frame.pixel }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    #[test]
    fn keeps_the_last_measured_frames_per_point_and_shares_transforms() {
        let mut w = FrameWindow::new(2, 3);
        let mut pose = CameraToWorld::identity();
        for k in 0..6 {
            // Point 1 is occluded at samples 3 and 4.
            let f1 = if k == 3 || k == 4 { None } else { Some(Pixel::new(k as f64, 1.0)) };
            w.push(k, &pose, &[Some(Pixel::new(k as f64, 0.0)), f1]);
            pose = pose.advance(&Vector6::new(0.1, 0.0, 0.0, 0.0, 0.01, 0.0), 1.0);
        }
        let s0: Vec<usize> = w.frames(0).map(|f| f.sample).collect();
        let s1: Vec<usize> = w.frames(1).map(|f| f.sample).collect();
        assert_eq!(s0, vec![5, 4, 3]);
        assert_eq!(s1, vec![5, 2, 1]);
        w.update_relative(&pose);
        let r0 = w.relative(0);
        let r1 = w.relative(1);
        assert_eq!(r0[0].rotation, r1[0].rotation);
        let direct = w.frames(1).nth(1).unwrap().pose.relative_to(&pose);
        assert!((r1[1].rotation - direct.rotation).norm() < 1e-15);
        assert!((r1[1].t - direct.inverse_translation()).norm() < 1e-15);
        assert_eq!(r1[1].pixel, Pixel::new(2.0, 1.0));
    }

    #[test]
    fn aligned_frames_match_relative_frames_bit_for_bit() {
        let mut w = FrameWindow::new(3, 4);
        let mut pose = CameraToWorld::from_state(&crate::pose::EulerState::from_array([0.1, 1.0, 1.0, 0.7, 1.4, 0.6]));
        for k in 0..9 {
            // Point 2 is occluded at sample 6; at sample 7 no point is measured.
            let f = |i: usize| {
                (k != 7 && !(i == 2 && k == 6)).then(|| Pixel::new(10.0 * k as f64 + i as f64, -3.0 * k as f64))
            };
            w.push(k, &pose, &[f(0), f(1), f(2)]);
            pose = pose.advance(&Vector6::new(0.13, -0.07, 0.21, 0.05, -0.11, 0.09), 0.05);
        }
        w.update_shared(&pose);
        w.update_relative(&pose);
        assert!(w.aligned(2, 2).is_none(), "point 2 misses shared sample 6");
        assert!(w.aligned(2, 1).is_some());
        for point in 0..3 {
            for n in 1..=4 {
                let Some(a) = w.aligned(point, n) else {
                    assert_eq!(point, 2);
                    continue;
                };
                let rel = w.relative(point);
                assert_eq!(a.len(), n);
                for j in 0..n {
                    // Aligned frames are oldest first, relative ones newest first.
                    let r = &rel[n - 1 - j];
                    for (c, s) in a.rotation.iter().enumerate() {
                        assert_eq!(s[j].to_bits(), r.rotation[(c / 3, c % 3)].to_bits());
                    }
                    for c in 0..3 {
                        assert_eq!(a.t[c][j].to_bits(), r.t[c].to_bits());
                    }
                    assert_eq!((a.x[j], a.y[j]), (r.pixel.x, r.pixel.y));
                }
            }
        }
        w.clear();
        assert!(w.aligned(0, 1).is_none());
    }
}
