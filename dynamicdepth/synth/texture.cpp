#include "dynamicdepth/synth/texture.h"

#include <algorithm>
#include <cmath>

namespace dd::synth {

uint32_t hash3(int32_t x, int32_t y, int32_t z, uint32_t seed) {
  // A linear mix of the lattice coordinates, then murmur3's finaliser for the avalanche.
  uint32_t h = seed * 0x9e3779b9u + uint32_t(x) * 0x8da6b343u + uint32_t(y) * 0xd8163841u +
               uint32_t(z) * 0xcb1ab31fu;
  h ^= h >> 16;
  h *= 0x85ebca6bu;
  h ^= h >> 13;
  h *= 0xc2b2ae35u;
  h ^= h >> 16;
  return h;
}

float hash01(int32_t x, int32_t y, int32_t z, uint32_t seed) {
  return float(hash3(x, y, z, seed) >> 8) * (1.f / 16777216.f);
}

namespace {

inline float smooth(float t) {
  return t * t * (3.f - 2.f * t);
}
inline float smoothstep(float a, float b, float x) {
  return smooth(std::clamp((x - a) / (b - a), 0.f, 1.f));
}
inline Color mix(const Color& a, const Color& b, float t) {
  return a + (b - a) * t;
}

// Weight of a feature of frequency f (cycles per unit) under a pixel footprint r (units): 1 while
// it spans four pixels or more, 0 from two pixels down (the Nyquist limit), linear between.
inline float fade(double fr) {
  return float(std::clamp(2.0 - 4.0 * fr, 0.0, 1.0));
}

// Footprint of the pixel along a frame axis, and its largest extent.
inline double foot(const TexInput& in, int axis) {
  return std::abs(in.dpdu[axis]) + std::abs(in.dpdv[axis]) + 1e-5;
}
inline double foot_max(const TexInput& in) {
  return std::max({foot(in, 0), foot(in, 1), foot(in, 2)});
}
inline int major_axis(const Vector3d& n) {
  const Vector3d a = n.cwiseAbs();
  return a.x() >= a.y() && a.x() >= a.z() ? 0 : (a.y() >= a.z() ? 1 : 2);
}

// Fraction of the pixel [x - r/2, x + r/2] inside [a, b]: a box-filtered step pair.
inline float box(double x, double a, double b, double r) {
  const double lo = std::max(x - 0.5 * r, a), hi = std::min(x + 0.5 * r, b);
  return hi > lo ? float((hi - lo) / r) : 0.f;
}
// Integral from 0 to x of the indicator of the pulse train [kP, kP + w).
inline double pulse_int(double x, double P, double w) {
  const double k = std::floor(x / P);
  return k * w + std::min(x - k * P, w);
}
// Fraction of the pixel covered by the pulses [kP, kP + w): exact box filtering at any footprint
// (it tends to w / P, the pattern's mean, when the pixel covers many periods).
inline float pulse(double x, double P, double w, double r) {
  return float((pulse_int(x + 0.5 * r, P, w) - pulse_int(x - 0.5 * r, P, w)) / r);
}
// Lines of width w centred on the multiples of P.
inline float lines(double x, double P, double w, double r) {
  return pulse(x + 0.5 * w, P, w, r);
}

float value_noise3(double x, double y, double z, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const int ix = int(fx), iy = int(fy), iz = int(fz);
  const float tx = smooth(float(x - fx)), ty = smooth(float(y - fy)), tz = smooth(float(z - fz));
  float c[2];
  for (int k = 0; k < 2; ++k) {
    const float a = hash01(ix, iy, iz + k, seed), b = hash01(ix + 1, iy, iz + k, seed);
    const float d = hash01(ix, iy + 1, iz + k, seed), e = hash01(ix + 1, iy + 1, iz + k, seed);
    c[k] = (a + (b - a) * tx) * (1 - ty) + (d + (e - d) * tx) * ty;
  }
  return c[0] + (c[1] - c[0]) * tz;
}

// Fractal sums of value noise in about [-1, 1] (mostly [-0.5, 0.5]); x, y (z) and the footprint r
// in the same units (lattice cells of the first octave). Octaves above the footprint's limit fade.
float fbm2(double x, double y, double r, int octaves, uint32_t seed) {
  float sum = 0, amp = 0.5f;
  double f = 1;
  for (int o = 0; o < octaves; ++o, amp *= 0.5f, f *= 2) {
    const float w = fade(f * r);
    if (w <= 0) break;
    sum += amp * w * (value_noise2(x * f + 31.7 * o, y * f - 17.3 * o, seed + o) - 0.5f);
  }
  return 2.f * sum / (1.f - std::ldexp(1.f, -octaves));
}
// Anisotropic: frequencies sx, sy per unit along x, y with footprints rx, ry (units); an octave
// fades by its worse axis, so a pattern long along y survives where the pixel is long along y.
float fbm2a(double x, double y, double sx, double sy, double rx, double ry, int octaves,
            uint32_t seed) {
  float sum = 0, amp = 0.5f;
  double f = 1;
  for (int o = 0; o < octaves; ++o, amp *= 0.5f, f *= 2) {
    const float w = fade(f * std::max(sx * rx, sy * ry));
    if (w <= 0) break;
    sum += amp * w * (value_noise2(x * sx * f + 31.7 * o, y * sy * f - 17.3 * o, seed + o) - 0.5f);
  }
  return 2.f * sum / (1.f - std::ldexp(1.f, -octaves));
}
float fbm3(double x, double y, double z, double r, int octaves, uint32_t seed) {
  float sum = 0, amp = 0.5f;
  double f = 1;
  for (int o = 0; o < octaves; ++o, amp *= 0.5f, f *= 2) {
    const float w = fade(f * r);
    if (w <= 0) break;
    sum += amp * w * (value_noise3(x * f + 31.7 * o, y * f, z * f - 17.3 * o, seed + o) - 0.5f);
  }
  return 2.f * sum / (1.f - std::ldexp(1.f, -octaves));
}

// Lane lines, edge lines and zebra crossings on the road: coverage in [0, 1].
float markings(const Street& s, double x, double z, double rx, double rz) {
  const double hw = 0.06, ax = std::abs(x);
  float m = 0;
  if (s.centre_dashed) {
    m += box(x, -hw, hw, rx) * pulse(z, 9.0, 3.0, rz);
  } else {
    m += box(ax, 0.06, 0.18, rx);
  }
  for (int k = 1; k < s.lanes; ++k) {
    const double xc = k * s.lane_w;
    m += box(ax, xc - hw, xc + hw, rx) * pulse(z + 1.0, 12.0, 4.0, rz);
  }
  const double edge = s.lanes * s.lane_w;
  if (s.parking_w > 0) m += box(ax, edge - 0.15, edge, rx);
  for (double zc : s.crosswalks) {
    const float cz = box(z, zc, zc + 4.0, rz);
    if (cz > 0) m += cz * pulse(x + 0.25, 1.0, 0.5, rx) * box(ax, -1.0, edge - 0.3, rx);
  }
  return std::min(m, 1.f);
}

Color facade(const Sequence& seq, const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const int ax = major_axis(in.n);
  if (ax == 1) return m.c0 * 0.8f;  // roof and underside: never seen from the street
  const int sa = ax == 0 ? 2 : 0;   // the face's horizontal axis
  const double s = in.p[sa] - pr.lo[sa], len = pr.hi[sa] - pr.lo[sa];
  const double t = -in.p.y() - seq.street.kerb_h, top = -pr.lo.y() - seq.street.kerb_h;
  const double rs = foot(in, sa), rt = foot(in, 1), rm = std::max(rs, rt);
  const double fh = m.p[0], gf = m.p[1], cs = m.p[2];
  const double ww = m.p[3] * cs, wh = m.p[4] * fh, bl = m.p[7];
  const uint32_t seed = m.seed;

  Color wall;
  if (m.p[5] > 0.5f) {  // bricks in running bond
    const double bh = 0.075, mw = 0.012;
    const double row = std::floor(t / bh);
    const double shift = (int64_t(row) & 1) ? 0.5 * bl : 0.0;
    const float mortar = 1.f - (1.f - lines(t, bh, mw, rt)) * (1.f - lines(s + shift, bl, mw, rs));
    const float var = (hash01(int(std::floor((s + shift) / bl)), int(row), 0, seed) - 0.5f) * 0.4f *
                      fade(std::max(rs / bl, rt / bh));
    wall = m.c0 * (1.f + var + 0.12f * fbm2(s * 6, t * 6, rm * 6, 3, seed));
    wall = mix(wall, Color(0.7f, 0.68f, 0.64f), mortar);
  } else {  // plaster with stains and a cornice at every floor
    wall = m.c0 * (1.f + 0.12f * fbm2(s * 2.5, t * 2.5, rm * 2.5, 6, seed) +
                   0.14f * fbm2(s * 0.3, t * 0.3, rm * 0.3, 2, seed + 5));
    if (t > gf - 0.2) wall *= 1.f + 0.14f * lines(t - gf, fh, 0.2, rt);
  }
  wall *= 1.f - 0.3f * box(t, -1.0, 0.5, rt);  // darker plinth

  // Upper-floor windows on a grid centred on the face: frame colour c1, glass c2.
  const int ncol = std::max(1, int((len - 0.6) / cs));
  const double m0 = 0.5 * (len - ncol * cs);
  const double xs = s - m0 - 0.5 * (cs - ww), xt = t - gf - 0.9;
  const float in_s = box(s, m0, len - m0, rs), in_t = box(t, gf, top - 0.6, rt);
  const float cout = pulse(xs, cs, ww, rs) * in_s * pulse(xt, fh, wh, rt) * in_t;
  Color col = wall;
  if (cout > 0) {
    const double fw = 0.07;
    const float cin =
        pulse(xs - fw, cs, ww - 2 * fw, rs) * in_s * pulse(xt - fw, fh, wh - 2 * fw, rt) * in_t;
    const int ci = int(std::floor(xs / cs)), ri = int(std::floor(xt / fh));
    const float vf = fade(std::max(rs / cs, rt / fh));
    const float fy = std::clamp(float((xt - ri * fh) / wh), 0.f, 1.f);
    // Glass: a dark interior and a sky reflection mixed per window (a function of the window, not
    // of the viewpoint), curtains in some, and a cross of muntins in the frame colour.
    const float refl = (0.1f + 0.5f * hash01(ci, ri, 3, seed)) * vf + 0.35f * (1.f - vf);
    Color glass = m.c2 * (1.f + (hash01(ci, ri, 1, seed) - 0.5f) * 0.9f * vf) * (0.75f + 0.5f * fy);
    glass = mix(glass, Color(0.55f, 0.6f, 0.68f) * (0.7f + 0.5f * fy), refl);
    if (hash01(ci, ri, 2, seed) < 0.35f) {  // curtains in the upper part
      glass = mix(glass, Color(0.72f, 0.66f, 0.56f), box(fy, 0.55, 1.0, rt / wh) * vf);
    }
    const double wx = xs - ci * cs;  // position inside the window, from its left edge
    const float muntin =
        std::min(1.f, box(wx, 0.5 * ww - 0.03, 0.5 * ww + 0.03, rs) +
                          box(xt - ri * fh, 0.62 * wh - 0.03, 0.62 * wh + 0.03, rt));
    glass = mix(glass, m.c1, muntin);
    col = wall * (1.f - cout) + m.c1 * (cout - cin) + glass * cin;
  }
  // Ground floor: shop windows, or a door and small windows.
  if (m.p[6] > 0.5f) {
    const float c =
        pulse(s - 0.8, 4.5, 3.2, rs) * box(s, 0.5, len - 0.5, rs) * box(t, 0.6, gf - 0.5, rt);
    if (c > 0) {
      // A lit interior with displays (coloured noise), a reflection band, mullions every 1.1 m.
      const float n1 = fbm2(s * 1.5, t * 1.5, rm * 1.5, 4, seed + 9);
      const float n2 = fbm2(s * 0.7, t * 0.7, rm * 0.7, 3, seed + 13);
      Color shop = mix(m.c2 * 1.2f, Color(0.75f, 0.6f, 0.4f), std::clamp(0.45f + n2, 0.f, 1.f)) *
                   (1.f + 0.8f * n1);
      shop = mix(shop, Color(0.6f, 0.64f, 0.7f), 0.3f * box(t, gf - 1.4, gf - 0.5, rt));
      shop = mix(shop, m.c1 * 0.6f, lines(s - 0.8, 1.1, 0.06, rs));
      col = mix(col, shop, c);
    }
  } else {
    const float door = box(s, 0.5 * len - 0.6, 0.5 * len + 0.6, rs) * box(t, -1.0, 2.3, rt);
    const float win = pulse(xs, cs, ww, rs) * in_s * box(t, 1.0, 2.3, rt) * (1.f - door);
    col = mix(col, m.c2 * 0.9f, win);
    col = mix(col, m.c1 * 0.45f, door);
  }
  return col;
}

Color car_body(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const Vector3d& p = in.p;
  const int ax = major_axis(in.n);
  const double h = -p.y(), bottom = -pr.hi.y(), top = -pr.lo.y();
  const double rx = foot(in, 0), ry = foot(in, 1), rz = foot(in, 2);
  Color c =
      m.c0 * (1.f + 0.05f * fbm3(p.x() * 4, p.y() * 4, p.z() * 4, foot_max(in) * 4, 3, m.seed));
  if (ax == 1) return c;                             // bonnet and boot
  c = mix(c, m.c1, box(h, -1.0, bottom + 0.2, ry));  // bumpers and sills
  if (ax == 0) {                                     // sides: door seams and handles
    const double zm = 0.5 * (pr.lo.z() + pr.hi.z()), L = pr.hi.z() - pr.lo.z();
    const float seam = box(p.z(), zm - 0.008, zm + 0.008, rz) +
                       box(p.z(), zm + 0.24 * L - 0.008, zm + 0.24 * L + 0.008, rz) +
                       box(p.z(), zm - 0.3 * L - 0.008, zm - 0.3 * L + 0.008, rz);
    const float handle = (box(p.z(), zm + 0.05, zm + 0.2, rz) +
                          box(p.z(), zm - 0.3 * L + 0.05, zm - 0.3 * L + 0.2, rz)) *
                         box(h, top - 0.2, top - 0.15, ry);
    return c * (1.f - 0.6f * std::min(1.f, seam + handle));
  }
  const double xr = 0.5 * (pr.hi.x() - pr.lo.x()), ax_ = std::abs(p.x());
  const bool front = in.n.z() > 0;
  const float light = box(ax_, xr - 0.45, xr - 0.1, rx) * box(h, top - 0.25, top - 0.1, ry);
  c = mix(c, front ? Color(0.95f, 0.94f, 0.84f) : Color(0.72f, 0.07f, 0.05f), light);
  if (front) c = mix(c, m.c1, box(p.x(), -0.35, 0.35, rx) * box(h, top - 0.3, top - 0.12, ry));
  const float plate = box(p.x(), -0.26, 0.26, rx) * box(h, bottom + 0.08, bottom + 0.2, ry);
  const float chars = pulse(p.x() + 0.2, 0.07, 0.035, rx) * box(p.x(), -0.21, 0.21, rx) *
                      box(h, bottom + 0.11, bottom + 0.17, ry);
  c = mix(c, Color(0.88f, 0.88f, 0.84f), plate);
  return mix(c, Color(0.08f, 0.08f, 0.1f), chars);
}

Color car_cabin(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const Vector3d& p = in.p;
  const int ax = major_axis(in.n);
  if (ax == 1) return m.c0;  // roof
  const int sa = ax == 0 ? 2 : 0;
  const double s = p[sa], slo = pr.lo[sa], shi = pr.hi[sa];
  const double h = -p.y(), hlo = -pr.hi.y(), hhi = -pr.lo.y();
  const double rs = foot(in, sa), rt = foot(in, 1);
  float g = box(s, slo + 0.08, shi - 0.08, rs) * box(h, hlo + 0.04, hhi - 0.06, rt);
  if (ax == 0) g *= 1.f - box(s, 0.5 * (slo + shi) - 0.05, 0.5 * (slo + shi) + 0.05, rs);
  const float fy = std::clamp(float((h - hlo) / (hhi - hlo)), 0.f, 1.f);
  const Color glass =
      m.c1 * (0.7f + 0.6f * fy + 0.25f * fbm2(s * 1.5, h * 1.5, std::max(rs, rt) * 1.5, 3, m.seed));
  return mix(m.c0, glass, g);
}

Color tyre(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const int a = pr.axis, i = (a + 1) % 3, j = (a + 2) % 3;
  const double di = in.p[i] - pr.c[i], dj = in.p[j] - pr.c[j];
  const double rr = foot_max(in);
  if (major_axis(in.n) == a) {  // the wheel's face: a rim with spokes
    const double rho = std::sqrt(di * di + dj * dj);
    const float rim = box(rho, -1.0, 0.62 * pr.r, rr);
    const double ang = (std::atan2(dj, di) + M_PI) * (5.0 / (2 * M_PI));
    const float spoke = pulse(ang, 1.0, 0.45, rr / std::max(rho, 1e-3) * (5.0 / (2 * M_PI)));
    const Color rimc =
        m.c1 * (0.55f + 0.45f * spoke) * (1.f - 0.6f * box(rho, -1.0, 0.12 * pr.r, rr));
    return mix(m.c0, rimc, rim);
  }
  return m.c0 *
         (1.f + 0.35f * fbm3(in.p.x() * 20, in.p.y() * 20, in.p.z() * 20, rr * 20, 2, m.seed));
}

// Bus and truck cab: a band of side windows, a windscreen, a stripe.
Color bus_body(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const Vector3d& p = in.p;
  const int ax = major_axis(in.n);
  if (ax == 1) return m.c0 * 0.9f;
  const double h = -p.y(), H = -pr.lo.y();
  const double rx = foot(in, 0), ry = foot(in, 1), rz = foot(in, 2);
  Color c =
      m.c0 * (1.f + 0.06f * fbm3(p.x() * 3, p.y() * 3, p.z() * 3, foot_max(in) * 3, 3, m.seed));
  c = mix(c, m.c2, box(h, 1.0, 1.22, ry));
  c = mix(c, m.c1 * 0.3f, box(h, -1.0, 0.55, ry));
  float g = 0;
  if (ax == 0) {
    g = box(h, 1.55, H - 0.35, ry) * pulse(p.z() - pr.lo.z() - 0.3, 1.4, 1.22, rz) *
        box(p.z(), pr.lo.z() + 0.3, pr.hi.z() - 0.3, rz);
  } else {
    const double xr = 0.5 * (pr.hi.x() - pr.lo.x());
    g = box(std::abs(p.x()), -1.0, xr - 0.14, rx) * box(h, in.n.z() > 0 ? 1.3 : 1.9, H - 0.25, ry);
    const float light = box(std::abs(p.x()), xr - 0.45, xr - 0.12, rx) * box(h, 0.6, 0.8, ry);
    c = mix(c, in.n.z() > 0 ? Color(0.95f, 0.94f, 0.84f) : Color(0.72f, 0.07f, 0.05f), light);
  }
  const Color glass = m.c1 * (0.7f + 0.5f * float(std::clamp((h - 1.5) / 1.3, 0.0, 1.0)));
  return mix(c, glass, g);
}

// Truck cargo box: painted panels, an advertising band and a logo disc.
Color truck_box(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  const Vector3d& p = in.p;
  const int ax = major_axis(in.n);
  const double h = -p.y(), rr = foot_max(in), ry = foot(in, 1);
  Color c = m.c0 * (1.f + 0.08f * fbm3(p.x() * 2, p.y() * 2, p.z() * 2, rr * 2, 4, m.seed));
  if (ax == 1) return c;
  const int sa = ax == 0 ? 2 : 0;
  const double s = p[sa], mid = 0.5 * (pr.lo[sa] + pr.hi[sa]),
               hmid = 0.5 * (-pr.lo.y() - pr.hi.y());
  c *= 1.f - 0.5f * lines(s - pr.lo[sa], 0.6, 0.02, foot(in, sa));  // panel ribs
  c = mix(c, m.c1, box(h, hmid - 0.55, hmid - 0.25, ry));
  const double rho = std::hypot(s - mid, h - hmid - 0.35);
  return mix(c, m.c2, box(rho, -1.0, 0.5, rr));
}

Color leaves(const Material& m, const TexInput& in) {
  const Vector3d& p = in.p;
  const double r = foot_max(in);
  const float v = fbm3(p.x() * 3, p.y() * 3, p.z() * 3, r * 3, 5, m.seed);
  const float hue = fbm3(p.x() * 0.7, p.y() * 0.7, p.z() * 0.7, r * 0.7, 2, m.seed + 3);
  return mix(m.c0, m.c1, std::clamp(0.5f + hue, 0.f, 1.f)) * std::max(0.15f, 1.f + 1.3f * v);
}

Color sign_plate(const Material& m, const TexInput& in) {
  const Primitive& pr = *in.prim;
  if (major_axis(in.n) != 2) return Color(0.5f, 0.5f, 0.52f);  // the plate's edges
  const double dx = in.p.x() - 0.5 * (pr.lo.x() + pr.hi.x());
  const double dy = in.p.y() - 0.5 * (pr.lo.y() + pr.hi.y());
  const double hx = 0.5 * (pr.hi.x() - pr.lo.x()), hy = 0.5 * (pr.hi.y() - pr.lo.y());
  const double rx = foot(in, 0), ry = foot(in, 1);
  if (in.n.z() > 0) return Color(0.55f, 0.55f, 0.57f);  // the back
  const float inner =
      box(std::abs(dx), -1.0, hx - 0.05, rx) * box(std::abs(dy), -1.0, hy - 0.05, ry);
  Color c = mix(Color(0.92f, 0.92f, 0.92f), m.c0, inner);
  if (m.p[0] < 0.5f) {  // a white arrow
    const float arrow =
        box(dx, -0.05, 0.05, rx) * box(dy, -0.18, 0.12, ry) +
        box(std::abs(dx), -1.0, 0.16 + (dy + 0.12) * 0.9, rx) * box(dy, -0.28, -0.12, ry);
    c = mix(c, Color(0.95f, 0.95f, 0.95f), std::min(1.f, arrow) * inner);
  } else {  // a ring with a bar
    const double rho = std::hypot(dx, dy);
    const float bar = box(dy, -0.05, 0.05, ry) * box(dx, -0.15, 0.15, rx);
    c = mix(c, Color(0.1f, 0.1f, 0.1f), bar * box(rho, -1.0, 0.2, std::max(rx, ry)));
  }
  return c;
}

}  // namespace

float value_noise2(double x, double y, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int ix = int(fx), iy = int(fy);
  const float tx = smooth(float(x - fx)), ty = smooth(float(y - fy));
  const float a = hash01(ix, iy, 0, seed), b = hash01(ix + 1, iy, 0, seed);
  const float c = hash01(ix, iy + 1, 0, seed), d = hash01(ix + 1, iy + 1, 0, seed);
  return (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty;
}

Color ground_albedo(const Sequence& seq, const TexInput& in) {
  const Street& s = seq.street;
  const double x = in.p.x(), z = in.p.z();
  const double rx = foot(in, 0), rz = foot(in, 2), rr = std::max(rx, rz);
  if (in.ground_part == kGroundRoad) {
    const Material& m = seq.materials[s.asphalt];
    // Grain, then streaks along the street (which survive the long footprint of distant road),
    // stains, wheel tracks, and the odd repaired patch or manhole in a 6 m x 10 m cell grid.
    float g = 1.f + 0.34f * fbm2(x * 5, z * 5, rr * 5, 5, m.seed) +
              0.3f * fbm2a(x, z, 2.5, 0.3, rx, rz, 4, m.seed + 5) +
              0.15f * fbm2(x * 1.2, z * 1.2, rr * 1.2, 2, m.seed + 11) +
              0.3f * fbm2(x * 0.25, z * 0.25, rr * 0.25, 3, m.seed + 7);
    const double lane = std::fmod(std::abs(x), s.lane_w) - 0.5 * s.lane_w;  // from lane centre
    if (std::abs(x) < s.lanes * s.lane_w) g -= 0.1f * box(std::abs(lane), 0.55, 1.05, rx);
    const int cx = int(std::floor(x / 6.0)), cz = int(std::floor(z / 10.0));
    const float h = hash01(cx, cz, 0, m.seed);
    if (h < 0.3f) {
      const double x0 = cx * 6.0 + 0.5 + 3.0 * hash01(cx, cz, 1, m.seed);
      const double z0 = cz * 10.0 + 0.5 + 5.0 * hash01(cx, cz, 2, m.seed);
      const double w = 0.8 + 1.7 * hash01(cx, cz, 3, m.seed);
      const double l = 1.0 + 3.5 * hash01(cx, cz, 4, m.seed);
      g += (h < 0.15f ? -0.18f : 0.14f) * box(x, x0, x0 + w, rx) * box(z, z0, z0 + l, rz);
    } else if (h > 0.93f) {
      const double mx = cx * 6.0 + 1.0 + 4.0 * hash01(cx, cz, 5, m.seed);
      const double mz = cz * 10.0 + 1.0 + 8.0 * hash01(cx, cz, 6, m.seed);
      const double rho = std::hypot(x - mx, z - mz);
      g += -0.35f * box(rho, -1.0, 0.32, rr) + 0.25f * box(rho, 0.26, 0.3, rr);
    }
    Color c = m.c0 * g;
    c *= 1.f - 0.1f * (1.f - box(std::abs(x), -1.0, s.lanes * s.lane_w, rx));  // parking strip
    const float mk = markings(s, x, z, rx, rz);
    if (mk > 0) {
      const float wear = 0.85f + 0.3f * fbm2(x * 2, z * 2, rr * 2, 3, m.seed + 3);
      c = mix(c, Color(0.86f, 0.86f, 0.84f) * wear, mk);
    }
    return c;
  }
  const Material& k = seq.materials[s.kerb];
  if (in.ground_part == kGroundKerb) {
    const double y = in.p.y(), ry = foot(in, 1);
    return k.c0 * (1.f + 0.2f * fbm2(z * 6, y * 6, std::max(rz, ry) * 6, 3, k.seed)) *
           (1.f - 0.5f * lines(z, 1.0, 0.015, rz));
  }
  const Material& m = seq.materials[s.paving];
  const double sl = m.p[0];
  const float grout = 1.f - (1.f - lines(x, sl, 0.012, rx)) * (1.f - lines(z, sl, 0.012, rz));
  const float var = (hash01(int(std::floor(x / sl)), int(std::floor(z / sl)), 0, m.seed) - 0.5f) *
                    0.3f * fade(rr / sl);
  Color c =
      m.c0 * (1.f + var + 0.22f * fbm2(x * 8, z * 8, rr * 8, 3, m.seed)) * (1.f - 0.4f * grout);
  const float kc = box(std::abs(x) - s.road_half, -1.0, 0.25, rx);  // the kerb stone's top
  if (kc > 0) {
    const Color kerb = k.c0 * (1.f + 0.2f * fbm2(z * 6, x * 6, rr * 6, 3, k.seed)) *
                       (1.f - 0.5f * lines(z, 1.0, 0.015, rz));
    c = mix(c, kerb, kc);
  }
  return c;
}

Color albedo(const Sequence& seq, const Material& m, const TexInput& in) {
  const Vector3d& p = in.p;
  switch (m.type) {
    case MatType::Facade:
      return facade(seq, m, in);
    case MatType::Metal:
      return m.c0 *
             (1.f + 0.15f * fbm3(p.x() * 3, p.y() * 0.4, p.z() * 3, foot_max(in) * 3, 3, m.seed));
    case MatType::SignPlate:
      return sign_plate(m, in);
    case MatType::Bark:
      return m.c0 *
             (1.f + 0.4f * fbm3(p.x() * 8, p.y() * 1.5, p.z() * 8, foot_max(in) * 8, 3, m.seed));
    case MatType::Leaves:
      return leaves(m, in);
    case MatType::CarBody:
      return car_body(m, in);
    case MatType::CarCabin:
      return car_cabin(m, in);
    case MatType::Tyre:
      return tyre(m, in);
    case MatType::BusBody:
      return bus_body(m, in);
    case MatType::TruckBox:
      return truck_box(m, in);
    case MatType::Cloth: {
      Color c = m.c0 * (1.f + 0.25f * fbm3(p.x() * 10, p.y() * 10, p.z() * 10, foot_max(in) * 10, 3,
                                           m.seed));
      if (m.p[0] > 0.5f) c = mix(c, m.c1, lines(p.y(), 0.1, 0.05, foot(in, 1)));
      return c;
    }
    case MatType::Head: {
      const Primitive& pr = *in.prim;
      const double ry = foot(in, 1), rz = foot(in, 2);
      const float hair = std::min(
          1.f, box(p.y() - pr.c.y(), -1.0, -0.02, ry) +
                   box(p.z() - pr.c.z(), -1.0, -0.03, rz) * box(p.y() - pr.c.y(), -1.0, 0.05, ry));
      return mix(m.c0, m.c1, hair);
    }
    case MatType::Asphalt:
    case MatType::Kerb:
    case MatType::Paving:
      return m.c0;
  }
  return m.c0;
}

Color sky_color(const Lighting& light, const Vector3d& dir, double r_angle) {
  const Vector3d dn = dir.normalized();
  const double up = -dn.y();
  const float g = std::sqrt(float(std::clamp(up, 0.0, 1.0)));
  Color c = mix(light.sky_horizon, light.sky_zenith, g);
  if (up > 0.01) {
    // Clouds on a plane far above: a function of direction only, as befits infinity.
    const double X = dn.x() / up, Z = dn.z() / up, r = r_angle / (up * up);
    const float cl = fbm2(X * 0.8, Z * 0.8, r * 0.8, 6, light.seed);
    const float cov = smoothstep(0.0f, 0.35f, cl + light.clouds - 0.5f);
    c = mix(c, Color(0.93f, 0.93f, 0.95f), 0.9f * cov);
  }
  return c;
}

}  // namespace dd::synth
