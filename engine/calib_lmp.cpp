// calib-lmp: LIGGGHTS 3.8 driver with calib's parallel-bond model.
//
// The stock Debian LIGGGHTS has no breakable bond.  This program links libliggghts, reads a deck line by line and
// passes every line to the engine, except calib's own commands:
//
//   calib_bond create FIXID gap G rmul L kn KN ks KS ten T coh C [betan B] [betas B] [cut_x X]
//                     [shell_r R shell_kmul K shell_smul S] [axial_kmul K axial_smul S] [local A] [fa DEG]
//                     [duct D] [exact 1] [implicit K [sweeps J] [contacts 1 ckn KN ckt KT cgn GN cgt GT cmu MU]]
//                     [spin S]
//       Form bonds once between every pair whose surface gap is <= G (m) and install the bond force callback on the
//       `fix FIXID all external pf/callback 1 1` defined earlier in the deck.  Bonds crossing the plane x = X are
//       counted separately (the cut plane).
//   calib_bond breaks FILE          every break: step,time,id1,id2,mode,x,y,z,sigma,tau,fn,fs
//   calib_bond dump FILE every N    intact bond state every N steps (tests)
//   calib_bond list FILE            the bonds as formed: id1,id2,d0,area,cross
//   calib_bond timer reset          zero the bond-time account printed at exit (CALIB_BOND_TIME)
//   calib_bond check_own            contacts: check every step that the own sums and factors kept between steps
//                                   equal fresh ones (largest relative difference printed at exit: CALIB_OWN_CHECK)
//   calib_run NSTEPS every N series FILE [force FIXID] [stop_frac F] [post_sever S] [ends XL XR]
//       run NSTEPS in chunks of N, writing step,time,natoms,intact,intact_cross,connected,fx,fy,fz,ke per chunk
//       (ke: the atoms' translational + rotational kinetic energy at the chunk's end); stop
//       early when the straw is severed and |fz| fell below F x peak, or S steps after it was first severed.  Severed: no path of intact bonds joins a
//       particle with x < XL to one with x > XR (with `ends`), else every bond crossing the cut plane is broken.
//
// Parallel bond (Potyondy & Cundall 2004, PFC 5 linear parallel bond): bond radius Rb = rmul*min(R1,R2),
// A = pi Rb^2, I = pi Rb^4/4, J = pi Rb^4/2.  Normal force Fn = kn A (d - d0) (tension > 0, exact form of the
// incremental update); shear force, twisting and bending moments are incremental:
//   dFs = -ks A dUs,   dMt = -ks J dTheta_t,   dMb = -kn I dTheta_b,
// rotated with the contact plane each step.  Breaks when sigma = Fn/A + |Mb| Rb/I >= ten (tension/bending) or
// tau = |Fs|/A + |Mt| Rb/J >= coh - sigma_n tan(fa) (shear/twist; sigma_n = Fn/A, tension > 0; `fa` PFC 5's pb_fa).  Optional viscous bond damping with critical ratios betan, betas:
// c = 2 beta sqrt(m_eff k) on the relative normal/shear velocity (not counted in the strength check).
// The dashpot force -c v acts on the half-step velocity (velocity Verlet), which bounds dt: one mode of mass m is
// stable while dt c/(2 m) + dt^2 w^2/4 <= 1.  `exact 1` integrates each dashpot exactly over the step instead, on the
// bond's share of its atoms' masses: c_eff = (m_b/dt)(1 - exp(-c dt/m_b)), which relaxes the pair's relative velocity
// by exp(-c dt/m_b) per step; m_b is the relative normal mass 1/m_b = n1/m1 + n2/m2 (shear: the contact point's,
// 1/m_b = n1 (1/m1 + a1^2/I1) + n2 (1/m2 + a2^2/I2); a: centre to contact point, I = 2/5 m R^2, n: the atom's
// bonds when formed).  Summed over the bonds, dt C_eff <= M for any damping, so with bond springs alone the step is
// bounded while dt <= sqrt(2)/w_max; an isolated pair (n = 1) is the exact two-body dashpot, bounded while
// w^2 dt^2 <= 2 (1 + exp(-c dt/m_b)).  c_eff -> c as dt -> 0.  The timestep must not change after the bonds form.
// Ductile bond, `duct D` (D > 0; 0 = brittle): a bond that reaches a strength yields instead of breaking.  It keeps
// carrying that strength (perfectly plastic return mapping: tension/bending scales Fn (if tensile) and Mb back onto
// sigma A = ten A, the rest length growing by the plastic stretch; shear/twist scales Fs and Mt onto tau A =
// (coh - sigma tan fa) A) and accumulates the excess it removes, as a multiple of the strength: p += excess/(ten A)
// and excess/(coh A).  It breaks once p >= D, i.e. after a plastic displacement of D elastic-limit displacements
// (ten/kn in pure tension, coh/ks in pure shear), so its fracture work is (1/2 + D) ten^2 A/kn in tension.
// Per-bond multipliers (calib's effect library): bonds in an outer shell (midpoint further than shell_r from the x
// axis: rind over pith) and axial anisotropy (1 + (mul - 1) cos^2 of the bond's angle to the straw axis).
// Local damping (PFC 5, Cundall 1987), `local A`: after the bond forces, every force and moment component of every
// atom is reduced by A |F| against the sign of its velocity, F_i -= A |F_i| sign(v_i) (and M_i -= A |M_i| sign(w_i)):
// non-viscous, it removes energy from accelerating motion only.  The callback is the deck's last post_force, so F is
// each atom's whole unbalanced force (contacts, walls, gravity, bonds).
// Rotational inertia scaling, `spin S` (S >= 1; 1 = off): the callback, the deck's last post_force, divides every
// atom's whole torque by S, so nve/sphere turns it as a sphere of inertia S x 2/5 m R^2 (translation unchanged).  A
// quasi-static device like a faster blade (PFC's density scaling, on the spin only): it slows the shear + spin modes
// that set the timestep; valid where shown not to change F_max.  Exact dashpots and the kinetic energy use S I.
// Implicit bond shear dashpots, `implicit K`: each atom's velocity update is made implicit in its own velocity for
// its bonds' shear dashpots.  The callback has the atom's whole force and torque F (6-vector; contacts, walls and
// bonds, every dashpot at the half-step velocity u as usual) and its own shear-dashpot matrix
// C = sum over its bonds of cs P^T Pt P, P = [I, -a [n]x] (the contact point's velocity from the atom's q = (v, w)),
// Pt = I - n n^T, a the centre-to-contact-point distance along n.  With u+ = u + dt M^-1 F', F' = F + C u - C u+
// (the atom's own part of its shear dashpots taken at the new velocity) gives F' = M (M + dt C)^-1 F: a 6 x 6 SPD
// solve per atom, M = diag(m, m, m, S I, S I, S I).  F' = F when F = 0 (a steady motion keeps its dashpot force
// c v, unlike `exact`), and F' -> F as dt -> 0.  A pair's relative mode steps with u+ = ((m - dt c)/(m + dt c)) u
// - ..., bounded while dt <= 2/w for any c: the step limit is that of the other dashpots and the springs.
// C and its solve's factors are formed every K steps (K = 1: every step), on every setup call and after the atoms are
// renumbered; a bond that breaks leaves them at once.  In between C lags the bonds' turning (by K steps at most),
// and a step costs one 6 x 6 product per atom instead of the sums over the bonds and the solve.
// Jacobi sweeps, `sweeps J` (with implicit; 0 = off): the atom's own block D = M + dt C_ii alone adds dt C_ii to its
// inertia in every motion, a rigid one too (C is zero there).  Each sweep z <- D^-1 (F - dt C_off z) over the
// neighbours' part C_off (the bonds' normals and contact offsets as C was formed) takes z towards the coupled
// solve (M + dt C) z = F, F' = M z, under which a uniform force is a uniform acceleration; on a smooth motion the
// error falls by r = dt c/(m + dt c) per sweep.  A sweep costs one pass over the bonds and one 6 x 6 product per atom.
// Implicit contact shear dashpots, `contacts 1` (with implicit; ckn, ckt, cgn, cgt, cmu: the deck's ball-ball kn, kt,
// gamman, gammat per mass and friction of pair gran model hooke/stiffness tangential history): every step, the
// ball-ball contacts whose tangential dashpot LIGGGHTS applied, i.e. touching and sticking (kt |shear| <= mu |Fn|,
// Fn = kn dn - gamman meff vn, the shear history as the pair left it), join C as links like the bonds' shear
// dashpots: normal from i to j, contact offsets Ri - dn/2 and -(Rj - dn/2) (LIGGGHTS' contact radii), cs = gammat
// meff.  Contacts change every step, so C and every atom's factors are then formed every step (the bonds' part still
// every K steps), and the sweeps pass over the contacts too.  A sliding contact (no dashpot) stays out of C.
// A bonded pair keeps its contact, and nearly every touching pair in a straw is bonded: its contact is tested in the
// bond pass (the bond holds the pair's shear history) and its dashpot joins the bond's link, at the normal and
// contact offsets (the bond's: (d + Ri - Rj)/2 from i) C's bond part was formed with; the unbonded pairs are
// tested apart, and a bond that breaks hands its pair's contact to them.
// Serial only (boundary f f f, one process): forces on ghost atoms are not reverse-communicated by fix external.

#include "lammps.h"
#include "atom.h"
#include "comm.h"
#include "fix.h"
#include "fix_external.h"
#include "force.h"
#include "input.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "pair.h"
#include "update.h"
#include "library.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <immintrin.h>

using namespace LAMMPS_NS;

namespace {

struct Vec {
  double x, y, z;
};
inline Vec operator+(Vec a, Vec b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec operator-(Vec a, Vec b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec operator*(double s, Vec a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec a, Vec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec cross(Vec a, Vec b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(Vec a) { return std::sqrt(dot(a, a)); }
inline Vec load(const double *p) { return {p[0], p[1], p[2]}; }
// A symmetric 3 x 3 matrix (xx, xy, xz, yy, yz, zz) and its product with a vector (own_solve; the inverse is
// S3t's, in the factors).
struct Sym3 {
  double xx, xy, xz, yy, yz, zz;
  Vec operator*(Vec v) const {
    return {xx * v.x + xy * v.y + xz * v.z, xy * v.x + yy * v.y + yz * v.z, xz * v.x + yz * v.y + zz * v.z};
  }
};
inline void add(double *p, Vec a) { p[0] += a.x; p[1] += a.y; p[2] += a.z; }

// Bonds in structure-of-arrays form; broken bonds are swap-removed so the hot loop touches intact bonds only.
// The kernel is bound by memory traffic, so the per-bond constants it reads are single precision (relative error
// 6e-8, far below any tolerance); the rest length and the incrementally updated state stay double.
struct Bonds {
  std::vector<int> t1, t2;            // atom tags
  std::vector<int> i, j;              // cached local indices (refreshed after every neighbor build / sort)
  std::vector<double> d0, A;          // rest length, bond area
  std::vector<float> knA, ksA;        // kn A, ks A (N/m)
  std::vector<float> rb2, rbm;        // Rb^2 and 4/Rb: kn I = kn A Rb^2/4, ks J = ks A Rb^2/2, A Rb/I = 4/Rb
  std::vector<float> cn, cs;          // dashpot coefficients (N s/m)
  std::vector<float> tenA, cohA;      // breaking loads: pb_ten A, pb_coh A (N)
  std::vector<float> dr;              // R1 - R2 (radii do not change: saves two gathers per bond)
  std::vector<double> fsx, fsy, fsz;  // shear force on atom 2
  std::vector<double> mbx, mby, mbz;  // bending moment on atom 2
  std::vector<double> mt;             // twisting moment on atom 2 about n
  std::vector<double> ep;             // ductile bonds: accumulated plastic excess, in units of the strength
  std::vector<char> cross;            // crosses the cut plane
  std::vector<float> onx, ony, onz, oai, oaj;  // implicit sweeps: normal and contact offsets when C was formed
  std::vector<double> rsum, meff;     // contacts: R1 + R2 and the pair's m1 m2/(m1 + m2)
  std::vector<const double *> h;      // contacts: the pair's shear history in pair gran's list (null: cannot touch)
  std::vector<float> cc, csw;         // contacts: its contact's shear dashpot while it sticks (else 0), cs + cc
  std::vector<float> ccs;             // contacts: the cc its atoms' sums ownb hold
  size_t size() const { return t1.size(); }
  void remove(size_t k) {             // swap-remove bond k
    const size_t e = size() - 1;
    auto mv = [&](auto &v) { if (v.empty()) return; v[k] = v[e]; v.pop_back(); };
    mv(t1); mv(t2); mv(i); mv(j); mv(d0); mv(A); mv(knA); mv(ksA); mv(rb2); mv(rbm);
    mv(cn); mv(cs); mv(tenA); mv(cohA); mv(dr); mv(mt); mv(ep); mv(cross);
    mv(fsx); mv(fsy); mv(fsz); mv(mbx); mv(mby); mv(mbz); mv(onx); mv(ony); mv(onz); mv(oai); mv(oaj);
    mv(rsum); mv(meff); mv(h); mv(cc); mv(csw); mv(ccs);
  }
  void permute(const std::vector<unsigned> &p) {  // bond k becomes old bond p[k]
    auto ap = [&](auto &v) {
      if (v.empty()) return;
      auto t = v;
      for (size_t k = 0; k < p.size(); ++k) t[k] = v[p[k]];
      v.swap(t);
    };
    ap(t1); ap(t2); ap(i); ap(j); ap(d0); ap(A); ap(knA); ap(ksA); ap(rb2); ap(rbm);
    ap(cn); ap(cs); ap(tenA); ap(cohA); ap(dr); ap(mt); ap(ep); ap(cross);
    ap(fsx); ap(fsy); ap(fsz); ap(mbx); ap(mby); ap(mbz); ap(onx); ap(ony); ap(onz); ap(oai); ap(oaj);
    ap(rsum); ap(meff); ap(h); ap(cc); ap(csw); ap(ccs);
  }
};

// Dashpot links that are not bonds (`contacts 1`): atoms, normal from i to j, signed contact offsets (the contact
// point is at x_i + ai n and x_j + aj n), shear dashpot (N s/m); the float layout of the bonds' sweep geometry.
// The arrays hold `cap` rows, the first n of them links: put() writes row n and keeps it only when asked (keep), so
// the test that decides needs no branch.
struct Links {
  std::vector<int> i, j;
  std::vector<float> nx, ny, nz, ai, aj, cs;
  size_t n = 0;
  size_t size() const { return n; }
  void clear() { n = 0; }
  void reserve(size_t cap) {
    if (i.size() >= cap) return;
    for (auto *v : {&i, &j}) v->resize(cap);
    for (auto *v : {&nx, &ny, &nz, &ai, &aj, &cs}) v->resize(cap);
  }
  void put(bool keep, int a, int b, double x, double y, double z, double pa, double pb, double c) {
    i[n] = a; j[n] = b; nx[n] = (float)x; ny[n] = (float)y; nz[n] = (float)z;
    ai[n] = (float)pa; aj[n] = (float)pb; cs[n] = (float)c;
    n += keep;
  }
};

// `contacts 1`: the pairs of pair gran's neighbour list that can touch before they are listed again (closer than
// radsum + skin/2 when listed, with their shear history); listed again when LIGGGHTS rebuilds its list or an atom
// has moved skin/4 since, so every touching pair is among them, in the list's order.  A bonded pair's history goes
// to its bond (Bonds::h), whose pass 1 tests its contact; Near keeps the unbonded pairs.
struct Near {
  std::vector<int> i, j;
  std::vector<const double *> h;
  std::vector<double> x0;  // the atoms' positions when listed
  bigint stamp = -1;       // neighbor->ncalls then
  int nlocal = -1;
};

struct Model {
  LAMMPS *lmp = nullptr;
  Bonds b;
  bool created = false;
  bigint last_step = -1;
  bigint index_stamp = -1;   // neighbor->ncalls when the local indices were cached
  int index_nlocal = -1;     // nlocal then
  double *fext_zeroed = nullptr;  // the fix external array last cleared, and its length then
  int fext_nlocal = -1;
  long total = 0, total_cross = 0, intact_cross = 0;
  FILE *breaks = nullptr;
  FILE *dump = nullptr;
  int dump_every = 0;
  double local_alpha = 0;  // local damping coefficient (0 = off)
  double tan_fa = 0;       // tan of the bond friction angle (0 = off)
  double duct = 0;         // ductility D of the bonds (0 = brittle)
  bool exact = false;      // exact bond dashpots (c_eff at exact_dt)
  double exact_dt = 0;
  double spin = 1;         // rotational inertia multiplier S (torques divided by S)
  bool implicit = false;   // bond shear dashpots implicit in each atom's own velocity
  int own_every = 1;       // implicit: the atoms' shear-dashpot matrices are formed every own_every steps
  std::vector<double> own; // implicit: per atom, sum cs Pt (6), sum cs a n (3), sum cs a^2 Pt (6)
  std::vector<double> fac; // implicit: per atom, its solve's factors A^-1 (6), dt b (3), S^-1 (6)
  bigint own_step = -1;    // the step, atom count and dt they were formed at
  int own_nlocal = -1;
  double own_dt = 0;
  bool own_valid = false;  // false once the atoms are renumbered (refresh_indices)
  int sweeps = 0;          // implicit: Jacobi sweeps over the neighbours' part of C (0 = each atom's own part only)
  std::vector<double> zv, zw, z2v, z2w, yv, yw;  // implicit: per atom iterates z = (v, w) and right-hand side y
  bool contacts = false;   // implicit: the sticking ball-ball contacts' shear dashpots join C every step
  double ckn = 0, ckt = 0, cgn = 0, cgt = 0, cmu = 0;  // the pair's kn, kt, gamman, gammat (per mass), friction
  Links c;                 // contacts: this step's sticking ball-ball contacts
  Near near;               // contacts: the pairs that can touch
  std::vector<double> ownc;  // contacts: own sums of the bonds (own) plus the contacts'
  std::vector<double> ownb;  // contacts: own sums of the bonded pairs' sticking contacts (ccs), kept between steps
  std::vector<unsigned> flipped;  // contacts: this step's bonds whose cc differs from ccs
  std::vector<int> dirty;          // contacts: atoms whose own sums changed this step (refactored)
  std::vector<char> is_dirty;      // contacts: per atom, in dirty
  std::vector<int> linked;         // contacts: the atoms of the previous step's links
  double contact_links = 0;  // contacts: links summed over the steps (CALIB_BOND_TIME)
  size_t bonded_links = 0;   // contacts: this step's sticking contacts of bonded pairs
  double seconds = 0;     // wall time inside the bond callback
  bool check_on = false;    // `calib_bond check_own` (tests): the sums kept between steps checked every step
  double own_check = 0;     // their largest relative difference from a fresh sum
  long own_checked = 0;     // the steps checked
  double bond_steps = 0;  // number of bond updates done
};

Model g;

void die(const std::string &msg) {
  std::fprintf(stdout, "ERROR: %s\n", msg.c_str());
  std::fflush(stdout);
  std::exit(1);
}

void record_break(size_t k, bigint step, double time, const char *mode, Vec c, double sigma, double tau, double fn,
                  double fs) {
  if (g.b.cross[k]) --g.intact_cross;
  if (g.breaks)
    std::fprintf(g.breaks, "%ld,%.9g,%d,%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n", (long)step, time, g.b.t1[k],
                 g.b.t2[k], mode, c.x, c.y, c.z, sigma, tau, fn, fs);
  g.b.remove(k);
}

// Re-map bond tags to local indices (after a neighbor build atoms may be sorted, migrated or lost).  A bond that
// lost an atom is recorded as broken ("lost") and removed here, so the force kernel never sees an invalid index.
void refresh_indices(Atom *atom, bigint step, double time) {
  Bonds &b = g.b;
  const int nlocal = atom->nlocal;
  for (size_t k = b.size(); k-- > 0;) {
    const int i = atom->map(b.t1[k]), j = atom->map(b.t2[k]);
    if (i != b.i[k] || j != b.j[k]) g.own_valid = false;  // per-atom arrays are indexed by the old numbers
    b.i[k] = i;
    b.j[k] = j;
    if (b.i[k] < 0 || b.j[k] < 0 || b.i[k] >= nlocal || b.j[k] >= nlocal)
      record_break(k, step, time, "lost", {NAN, NAN, NAN}, NAN, NAN, NAN, NAN);
  }
  // Keep the bonds sorted by (i, j) local index, i.e. in the atoms' memory order (LAMMPS sorts atoms spatially every
  // 1000 steps, and breaks swap bonds out of order): the kernel then walks the atom arrays nearly sequentially
  // (5 % faster on the paper's straw), and pass 2 sums each atom's share as one group.
  size_t descents = 0;
  for (size_t k = 1; k < b.size(); ++k) descents += b.i[k] < b.i[k - 1];
  if (descents > b.size() / 64) {
    std::vector<unsigned> p(b.size());
    for (size_t k = 0; k < p.size(); ++k) p[k] = (unsigned)k;
    std::sort(p.begin(), p.end(), [&](unsigned u, unsigned w) {
      return b.i[u] != b.i[w] ? b.i[u] < b.i[w] : b.j[u] < b.j[w];
    });
    b.permute(p);
  }
}

// Bonds are processed in blocks: pass 1 computes every bond of the block (state update, strength check, the force
// and torques on both atoms) into small L1-resident scratch rows with no stores to the atoms, W bonds per SIMD
// vector (pass1_block); pass 2 adds the rows onto the atoms in bond order and records the (rare) breaks.  Broken
// bonds apply no force at the step they break and are swap-removed after the whole sweep, in descending order so
// that no pending index moves.
constexpr int BLOCK = 256;

struct Scratch {
  // one row (x, y, z, 0) per bond, so that pass 2 adds a row with two vector operations
  alignas(64) double fj[BLOCK][4];  // force on j (i gets -fj)
  alignas(64) double tj[BLOCK][4];  // torque on j
  alignas(64) double ti[BLOCK][4];  // torque on i
  alignas(64) double fi[BLOCK][4];  // implicit sweeps: force on i
  alignas(64) double fn[BLOCK];  // normal force (N), for the break record
  alignas(64) double nx[BLOCK], ny[BLOCK], nz[BLOCK], ai[BLOCK], aj[BLOCK];  // unit normal, contact offsets
  alignas(64) double dist[BLOCK], vn[BLOCK];  // contacts: distance and normal velocity (j from i) of the atoms
  uint64_t broken[BLOCK / 64];  // bit q: bond k0 + q breaks at this step
};

Scratch scratch;

// The per-bond physics of pass 1, written once for SIMD vectors of W bonds (GCC's vector operators on __m512d or
// __m256d).  The atoms' 3-vectors are loaded as (x, y) pairs, one atom per 128-bit lane, and transposed with one
// unpack each for x and y (z: one gather, or scalar loads): fewer instructions than three gathers per 3-vector.
// |d| and 1/|d| are the correctly rounded square root and division at every width, so the 8-, 4- and 1-wide
// paths give bit-identical results (an rsqrt14 estimate would make a cut's path depend on the CPU).
struct Pass1Args {
  const double *X, *V, *W;
  const int *BI, *BJ;
  const double *d0;
  const float *knA, *ksA, *rb2, *rbm, *cn, *cs, *tenA, *cohA, *DR;
  double *FSX, *FSY, *FSZ, *MBX, *MBY, *MBZ, *MT;
  double dt, adv;  // adv = 1 advances the state, 0 re-applies it (setup call)
  double tan_fa;   // tan of the bond friction angle: shear strength coh - sigma tan(fa)
  bool own;        // implicit shear dashpots: keep each bond's normal and contact offsets for own_shear
  bool contacts;   // keep its distance and normal velocity (bonded_contacts)
};

// One bond at a time (the tail of each block, and builds without AVX2): the same template code on plain doubles.
struct Simd1 {
  typedef double V;
  static constexpr int W = 1;
  static V ldf(const float *p) { return *p; }
  static V ldd(const double *p) { return *p; }
  static void st(double *p, V a) { *p = a; }
  static void sta(double *p, V a) { *p = a; }
  static void length(V d2, V &dist, V &inv) { dist = std::sqrt(d2); inv = 1.0 / dist; }
  static V abs(V a) { return std::fabs(a); }
  static void rows(double (*R)[4], V x, V y, V z) { R[0][0] = x; R[0][1] = y; R[0][2] = z; R[0][3] = 0.0; }
  static int le(V a, V b) { return a <= b; }
  static void load3(const double *__restrict P, const int *a, V &X, V &Y, V &Z) {
    X = P[3 * a[0]]; Y = P[3 * a[0] + 1]; Z = P[3 * a[0] + 2];
  }
};

#if defined(__AVX512F__) && defined(__AVX512DQ__)
struct Simd8 {
  typedef __m512d V;
  static constexpr int W = 8;
  static V ldf(const float *p) { return _mm512_cvtps_pd(_mm256_loadu_ps(p)); }
  static V ldd(const double *p) { return _mm512_loadu_pd(p); }
  static void st(double *p, V a) { _mm512_storeu_pd(p, a); }
  static void sta(double *p, V a) { _mm512_store_pd(p, a); }
  static void length(V d2, V &dist, V &inv) { dist = _mm512_sqrt_pd(d2); inv = 1.0 / dist; }
  static V abs(V a) { return _mm512_abs_pd(a); }
  static void rows(double (*R)[4], V x, V y, V z) {  // eight (x, y, z, 0) rows from three vectors: a transpose
    const V a0 = _mm512_unpacklo_pd(x, y), a1 = _mm512_unpackhi_pd(x, y);  // (x0 y0 | x2 y2 ..), (x1 y1 | ..)
    const V z0 = _mm512_setzero_pd(), b0 = _mm512_unpacklo_pd(z, z0), b1 = _mm512_unpackhi_pd(z, z0);
    const V p0 = _mm512_shuffle_f64x2(a0, b0, 0x44), q0 = _mm512_shuffle_f64x2(a1, b1, 0x44);  // lanes 0, 1
    const V p1 = _mm512_shuffle_f64x2(a0, b0, 0xEE), q1 = _mm512_shuffle_f64x2(a1, b1, 0xEE);  // lanes 2, 3
    _mm512_store_pd(R[0], _mm512_shuffle_f64x2(p0, q0, 0x88));  // rows 0, 1
    _mm512_store_pd(R[2], _mm512_shuffle_f64x2(p0, q0, 0xDD));  // rows 2, 3
    _mm512_store_pd(R[4], _mm512_shuffle_f64x2(p1, q1, 0x88));
    _mm512_store_pd(R[6], _mm512_shuffle_f64x2(p1, q1, 0xDD));
  }
  static int le(V a, V b) { return (int)_mm512_cmp_pd_mask(a, b, _CMP_LE_OQ); }
  static V xy(const double *P, const int *a, int o) {  // (x, y) of atoms a[o], a[o+2], a[o+4], a[o+6] in the lanes
    V r = _mm512_castpd128_pd512(_mm_loadu_pd(P + 3 * a[o]));
    r = _mm512_insertf64x2(r, _mm_loadu_pd(P + 3 * a[o + 2]), 1);
    r = _mm512_insertf64x2(r, _mm_loadu_pd(P + 3 * a[o + 4]), 2);
    return _mm512_insertf64x2(r, _mm_loadu_pd(P + 3 * a[o + 6]), 3);
  }
  static void load3(const double *__restrict P, const int *a, V &X, V &Y, V &Z) {
    const V r0 = xy(P, a, 0), r1 = xy(P, a, 1);
    X = _mm512_unpacklo_pd(r0, r1);
    Y = _mm512_unpackhi_pd(r0, r1);
    const __m256i a3 = _mm256_mullo_epi32(_mm256_loadu_si256((const __m256i *)a), _mm256_set1_epi32(3));
    Z = _mm512_i32gather_pd(a3, P + 2, 8);  // one gather for the eight z
  }
};
#endif
#if defined(__AVX2__)
struct Simd4 {
  typedef __m256d V;
  static constexpr int W = 4;
  static V ldf(const float *p) { return _mm256_cvtps_pd(_mm_loadu_ps(p)); }
  static V ldd(const double *p) { return _mm256_loadu_pd(p); }
  static void st(double *p, V a) { _mm256_storeu_pd(p, a); }
  static void sta(double *p, V a) { _mm256_store_pd(p, a); }
  static void length(V d2, V &dist, V &inv) { dist = _mm256_sqrt_pd(d2); inv = 1.0 / dist; }
  static V abs(V a) { return _mm256_andnot_pd(_mm256_set1_pd(-0.0), a); }
  static void rows(double (*R)[4], V x, V y, V z) {  // four (x, y, z, 0) rows: the 4 x 4 transpose
    const V z0 = _mm256_setzero_pd();
    const V a0 = _mm256_unpacklo_pd(x, y), a1 = _mm256_unpackhi_pd(x, y);  // (x0 y0 | x2 y2), (x1 y1 | x3 y3)
    const V b0 = _mm256_unpacklo_pd(z, z0), b1 = _mm256_unpackhi_pd(z, z0);
    _mm256_store_pd(R[0], _mm256_permute2f128_pd(a0, b0, 0x20));
    _mm256_store_pd(R[1], _mm256_permute2f128_pd(a1, b1, 0x20));
    _mm256_store_pd(R[2], _mm256_permute2f128_pd(a0, b0, 0x31));
    _mm256_store_pd(R[3], _mm256_permute2f128_pd(a1, b1, 0x31));
  }
  static int le(V a, V b) { return _mm256_movemask_pd(_mm256_cmp_pd(a, b, _CMP_LE_OQ)); }
  static void load3(const double *__restrict P, const int *a, V &X, V &Y, V &Z) {
    const V r0 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(P + 3 * a[0])),
                                      _mm_loadu_pd(P + 3 * a[2]), 1);
    const V r1 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(P + 3 * a[1])),
                                      _mm_loadu_pd(P + 3 * a[3]), 1);
    X = _mm256_unpacklo_pd(r0, r1);
    Y = _mm256_unpackhi_pd(r0, r1);
    Z = _mm256_set_pd(P[3 * a[3] + 2], P[3 * a[2] + 2], P[3 * a[1] + 2], P[3 * a[0] + 2]);
  }
};
#endif
std::vector<size_t> broken_now;
struct Unbonded { int i, j; const double *h; };  // contacts: the pairs of this step's broken bonds, for Near
std::vector<Unbonded> unbonded;

// A scratch row (x, y, z, 0) in a register, for pass 2: one AVX vector, else the plain Vec.
#if defined(__AVX2__)
typedef __m256d Row;
inline Row load_row(const double *r) { return _mm256_load_pd(r); }
inline Row zero_row() { return _mm256_setzero_pd(); }
// p[0..2] += v[0..2]: (x, y) as one 128-bit operation, z alone (never touches p[3], the next atom's x)
inline void add3(double *p, Row v) {
  _mm_storeu_pd(p, _mm_add_pd(_mm_loadu_pd(p), _mm256_castpd256_pd128(v)));
  p[2] += _mm_cvtsd_f64(_mm256_extractf128_pd(v, 1));
}
#else
typedef Vec Row;
inline Row load_row(const double *r) { return load(r); }
inline Row zero_row() { return {0.0, 0.0, 0.0}; }
inline void add3(double *p, Row v) { add(p, v); }
#endif

// Bonds k0 + q, q in [q0, m), W at a time as far as they go; returns the first q not done.
template <class S>
int pass1_block(const Pass1Args &A, Scratch &s, size_t k0, int q0, int m) {
  typedef typename S::V V;
  const int mw = q0 + ((m - q0) & ~(S::W - 1));
  const double adt = A.adv * A.dt;
  for (int q = q0; q < mw; q += S::W) {
    const size_t k = k0 + q;
    V xix, xiy, xiz, xjx, xjy, xjz;
    S::load3(A.X, A.BI + k, xix, xiy, xiz);
    S::load3(A.X, A.BJ + k, xjx, xjy, xjz);
    const V dx = xjx - xix, dy = xjy - xiy, dz = xjz - xiz;
    const V d2 = dx * dx + dy * dy + dz * dz;
    V dist, inv;
    S::length(d2, dist, inv);
    const V nx = dx * inv, ny = dy * inv, nz = dz * inv;
    const V dri = S::ldf(A.DR + k);  // contact point mid-gap: ai = Ri + gap/2, aj = -(Rj + gap/2)
    const V ai = 0.5 * (dist + dri), aj = -0.5 * (dist - dri);
    V wix, wiy, wiz, wjx, wjy, wjz, vix, viy, viz, vjx, vjy, vjz;
    S::load3(A.W, A.BI + k, wix, wiy, wiz);
    S::load3(A.W, A.BJ + k, wjx, wjy, wjz);
    S::load3(A.V, A.BI + k, vix, viy, viz);
    S::load3(A.V, A.BJ + k, vjx, vjy, vjz);
    // contact velocity of j relative to i: v_j + w_j x (aj n) - v_i - w_i x (ai n)
    const V vcx = vjx - vix + aj * (wjy * nz - wjz * ny) - ai * (wiy * nz - wiz * ny);
    const V vcy = vjy - viy + aj * (wjz * nx - wjx * nz) - ai * (wiz * nx - wix * nz);
    const V vcz = vjz - viz + aj * (wjx * ny - wjy * nx) - ai * (wix * ny - wiy * nx);
    const V vn = vcx * nx + vcy * ny + vcz * nz;
    const V vtx = vcx - vn * nx, vty = vcy - vn * ny, vtz = vcz - vn * nz;
    // stored shear force and bending moment, kept in the current contact plane, plus the increments (x adv)
    V fsx = S::ldd(A.FSX + k), fsy = S::ldd(A.FSY + k), fsz = S::ldd(A.FSZ + k);
    V mbx = S::ldd(A.MBX + k), mby = S::ldd(A.MBY + k), mbz = S::ldd(A.MBZ + k);
    const V kA = S::ldf(A.knA + k), sA = S::ldf(A.ksA + k), r2 = S::ldf(A.rb2 + k);
    const V fsn = A.adv * (fsx * nx + fsy * ny + fsz * nz), ks_dt = adt * sA;
    fsx -= fsn * nx + ks_dt * vtx; fsy -= fsn * ny + ks_dt * vty; fsz -= fsn * nz + ks_dt * vtz;
    const V wrx = wjx - wix, wry = wjy - wiy, wrz = wjz - wiz;
    const V wn = wrx * nx + wry * ny + wrz * nz;
    const V mt = S::ldd(A.MT + k) - adt * (0.5 * sA * r2) * wn;  // ks J = ks A Rb^2/2
    const V mbn = A.adv * (mbx * nx + mby * ny + mbz * nz), kn_dt = adt * (0.25 * kA * r2);  // kn I
    mbx -= mbn * nx + kn_dt * (wrx - wn * nx); mby -= mbn * ny + kn_dt * (wry - wn * ny);
    mbz -= mbn * nz + kn_dt * (wrz - wn * nz);
    S::st(A.FSX + k, fsx); S::st(A.FSY + k, fsy); S::st(A.FSZ + k, fsz);
    S::st(A.MBX + k, mbx); S::st(A.MBY + k, mby); S::st(A.MBZ + k, mbz);
    S::st(A.MT + k, mt);
    const V fn = kA * (dist - S::ldd(A.d0 + k));  // tension positive
    // sigma A = Fn + |Mb| A Rb/I >= ten A  and  tau A = |Fs| + |Mt| A Rb/J >= coh A  (A Rb/I = 4/Rb = 2 A Rb/J),
    // tested without square roots: |Mb| q >= r holds iff r <= 0 or (|Mb| q)^2 >= r^2 (the same for |Fs|)
    const V q4 = S::ldf(A.rbm + k);
    const V mb2 = (mbx * mbx + mby * mby + mbz * mbz) * (q4 * q4);
    const V fs2 = fsx * fsx + fsy * fsy + fsz * fsz;
    const V rt = S::ldf(A.tenA + k) - fn, rs = S::ldf(A.cohA + k) - A.tan_fa * fn - S::abs(mt) * q4 * 0.5;
    const V zero = rt - rt;
    const int mk = A.adv != 0.0 ? (S::le(rt, zero) | S::le(rt * rt, mb2) | S::le(rs, zero) | S::le(rs * rs, fs2)) : 0;
    s.broken[q >> 6] |= (uint64_t)mk << (q & 63);
    S::sta(s.fn + q, fn);
    if (A.own) {
      S::sta(s.nx + q, nx); S::sta(s.ny + q, ny); S::sta(s.nz + q, nz); S::sta(s.ai + q, ai); S::sta(s.aj + q, aj);
    }
    if (A.contacts) { S::sta(s.dist + q, dist); S::sta(s.vn + q, vn); }
    // force on j: spring (tension pulls j toward i) + shear + dashpots; i gets the opposite
    const V c = -fn - S::ldf(A.cn + k) * vn, csk = S::ldf(A.cs + k);
    const V fx = c * nx + fsx - csk * vtx, fy = c * ny + fsy - csk * vty, fz = c * nz + fsz - csk * vtz;
    S::rows(s.fj + q, fx, fy, fz);
    // torques: r x f with r = a n, plus the bond moment (+ on j, - on i)
    const V cx = ny * fz - nz * fy, cy = nz * fx - nx * fz, cz = nx * fy - ny * fx;  // n x fj
    const V mx = mt * nx + mbx, my = mt * ny + mby, mz = mt * nz + mbz;
    S::rows(s.tj + q, aj * cx + mx, aj * cy + my, aj * cz + mz);
    S::rows(s.ti + q, -ai * cx - mx, -ai * cy - my, -ai * cz - mz);
  }
  return mw;
}

// The widest SIMD this build has.
#if defined(__AVX512F__) && defined(__AVX512DQ__)
typedef Simd8 SimdN;
#elif defined(__AVX2__)
typedef Simd4 SimdN;
#else
typedef Simd1 SimdN;
#endif
constexpr int SIMD_WIDTH = SimdN::W;

// Bonds [k0, k0 + m): SimdN::W at a time, then the rest one by one.
inline void pass1(const Pass1Args &A, Scratch &s, size_t k0, int m) {
  pass1_block<Simd1>(A, s, k0, pass1_block<SimdN>(A, s, k0, 0, m), m);
}

inline double sgn(double a) { return (a > 0) - (a < 0); }

// PFC local damping on n force and n torque components: F -= alpha |F| sign(v), M -= alpha |M| sign(w).
void local_damping(double *__restrict F, const double *__restrict V, double *__restrict T,
                   const double *__restrict W, int n, double alpha) {
  for (int k = 0; k < n; ++k) {
    F[k] -= alpha * std::fabs(F[k]) * sgn(V[k]);
    T[k] -= alpha * std::fabs(T[k]) * sgn(W[k]);
  }
}

// `implicit 1`: add the intact bonds k0 .. k0 + m of a block to their atoms' own shear-dashpot sums g.own (per atom:
// sum cs Pt, sum cs a n, sum cs a^2 Pt, Pt = I - n n^T), from pass 1's normals and contact offsets (which pass 1
// keeps only then: Pass1Args::own).
void own_shear(const Scratch &s, size_t k0, int m, const float *__restrict cs) {
  double *__restrict acc = g.own.data();
  const int *__restrict BI = g.b.i.data(), *__restrict BJ = g.b.j.data();
  double sum_i[15] = {};  // the first atom's sums over its group of bonds (sorted by i), added once per group
  int cur = m ? BI[k0] : 0;
  auto flush = [&]() {
    double *o = acc + 15 * (size_t)cur;
    for (int p = 0; p < 15; ++p) { o[p] += sum_i[p]; sum_i[p] = 0.0; }
  };
  for (int q = 0; q < m; ++q) {
    if ((s.broken[q >> 6] >> (q & 63)) & 1) continue;
    const size_t k = k0 + q;
    const double c = cs[k], nx = s.nx[q], ny = s.ny[q], nz = s.nz[q];
    const double pt[6] = {c * (1 - nx * nx), -c * nx * ny, -c * nx * nz, c * (1 - ny * ny), -c * ny * nz,
                          c * (1 - nz * nz)};
    if (BI[k] != cur) { flush(); cur = BI[k]; }
    const double ai = s.ai[q], aj = s.aj[q], ii = ai * ai, jj = aj * aj;
    if (g.sweeps || g.contacts) {
      g.b.onx[k] = (float)nx; g.b.ony[k] = (float)ny; g.b.onz[k] = (float)nz;
      g.b.oai[k] = (float)ai; g.b.oaj[k] = (float)aj;
    }
    double *__restrict oj = acc + 15 * (size_t)BJ[k];
    for (int p = 0; p < 6; ++p) {
      sum_i[p] += pt[p]; sum_i[9 + p] += ii * pt[p];
      oj[p] += pt[p]; oj[9 + p] += jj * pt[p];
    }
    sum_i[6] += c * ai * nx; sum_i[7] += c * ai * ny; sum_i[8] += c * ai * nz;
    oj[6] += c * aj * nx; oj[7] += c * aj * ny; oj[8] += c * aj * nz;
  }
  if (m) flush();
}

// `implicit K` (see the header): the factors of atom i's solve of (M + dt C) z = F, C its own shear-dashpot matrix
// [[T, -[b]x], [[b]x, Rr]] with T = sum cs Pt, b = sum cs a n, Rr = sum cs a^2 Pt.  By the Schur complement of
// A = m + dt T: z_r = S^-1 (t - dt b x A^-1 f), z_t = A^-1 (f + dt b x z_r), S = S I + dt Rr + [dt b]x A^-1 [dt b]x.
// The factors v (A^-1, dt b, S^-1) from the own sums o, mass m and spin inertia is; no bonds (o[0], o[3], o[5] <= 0):
// M^-1.  Written once for a double and for a GCC vector of 8 atoms (factor_list): T is either.
template <class T> struct V3t { T x, y, z; };
template <class T> inline V3t<T> crs(V3t<T> a, V3t<T> b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class T> struct S3t {
  T xx, xy, xz, yy, yz, zz;
  V3t<T> operator*(V3t<T> v) const {
    return {xx * v.x + xy * v.y + xz * v.z, xy * v.x + yy * v.y + yz * v.z, xz * v.x + yz * v.y + zz * v.z};
  }
  S3t inverse() const {
    const T cxx = yy * zz - yz * yz, cxy = xz * yz - xy * zz, cxz = xy * yz - xz * yy;
    const T inv = 1.0 / (xx * cxx + xy * cxy + xz * cxz);
    return {cxx * inv, cxy * inv, cxz * inv, (xx * zz - xz * xz) * inv, (xy * xz - xx * yz) * inv,
            (xx * yy - xy * xy) * inv};
  }
};
inline double pick(bool c, double a, double b) { return c ? a : b; }
template <class M, class T> inline T pick(M c, T a, T b) { return c ? a : b; }

template <class T>
__attribute__((always_inline)) inline void factors(T m, T is, double dt, const T *o, T *v) {
  const T z{};
  const S3t<T> A{m + dt * o[0], dt * o[1], dt * o[2], m + dt * o[3], dt * o[4], m + dt * o[5]};
  const V3t<T> bb{dt * o[6], dt * o[7], dt * o[8]};
  const S3t<T> Ai = A.inverse();
  // S's (p, q) entry is D_pq + (b x (Ai (b x e_q)))_p
  const V3t<T> ex{z, bb.z, -bb.y}, ey{-bb.z, z, bb.x}, ez{bb.y, -bb.x, z};  // b x e_x, b x e_y, b x e_z
  const V3t<T> c0 = crs(bb, Ai * ex), c1 = crs(bb, Ai * ey), c2 = crs(bb, Ai * ez);
  const S3t<T> Sc{is + dt * o[9] + c0.x, dt * o[10] + c1.x, dt * o[11] + c2.x,
                  is + dt * o[12] + c1.y, dt * o[13] + c2.y, is + dt * o[14] + c2.z};
  const S3t<T> Si = Sc.inverse();
  const T im = 1.0 / m, ii = 1.0 / is;
  const T w[15] = {Ai.xx, Ai.xy, Ai.xz, Ai.yy, Ai.yz, Ai.zz, bb.x, bb.y, bb.z,
                   Si.xx, Si.xy, Si.xz, Si.yy, Si.yz, Si.zz};
  const T none[15] = {im, z, z, im, z, im, z, z, z, ii, z, z, ii, z, ii};
  const auto nobond = (o[0] <= 0) & (o[3] <= 0) & (o[5] <= 0);
  for (int p = 0; p < 15; ++p) v[p] = pick(nobond, none[p], w[p]);
}

// Atom i's factors into g.fac (15 arrays of g.own_nlocal values: the solve reads them across atoms).
void factor_atom(int i, double dt, const double *own) {
  Atom *atom = g.lmp->atom;
  const double m = atom->rmass[i], r = atom->radius[i];
  double v[15];
  factors<double>(m, g.spin * (0.4 * m * r * r), dt, own + 15 * (size_t)i, v);
  const size_t n = (size_t)g.own_nlocal;
  for (int p = 0; p < 15; ++p) g.fac[p * n + i] = v[p];
}

// The factors of the atoms idx[0..cnt) (factor_atom), into g.fac: 8 atoms at a time as one GCC vector each, then
// one by one.
typedef double v8d __attribute__((vector_size(64)));
void factor_list(const int *__restrict idx, int cnt, int nlocal, double dt, const double *__restrict own) {
  Atom *atom = g.lmp->atom;
  const double *__restrict RM = atom->rmass, *__restrict RR = atom->radius;
  double *__restrict fc = g.fac.data();
  const size_t n = (size_t)nlocal;
  const double spin = g.spin;
  int q = 0;
  for (; q + 8 <= cnt; q += 8) {
    v8d o[15], v[15], m, r;
    for (int k = 0; k < 8; ++k) {
      const int i = idx[q + k];
      for (int p = 0; p < 15; ++p) o[p][k] = own[15 * (size_t)i + p];
      m[k] = RM[i]; r[k] = RR[i];
    }
    factors<v8d>(m, spin * (0.4 * m * r * r), dt, o, v);
    for (int p = 0; p < 15; ++p)
      for (int k = 0; k < 8; ++k) fc[p * n + idx[q + k]] = v[p][k];
  }
  for (; q < cnt; ++q) {
    const int i = idx[q];
    const double m = RM[i];
    double v[15];
    factors<double>(m, spin * (0.4 * m * RR[i] * RR[i]), dt, own + 15 * (size_t)i, v);
    for (int p = 0; p < 15; ++p) fc[p * n + i] = v[p];
  }
}

// Every atom's factors (factor_list over 0..nlocal).
void factor_all(int nlocal, double dt, const double *__restrict own) {
  static std::vector<int> all;
  if ((int)all.size() < nlocal) {
    const int from = (int)all.size();
    all.resize(nlocal);
    for (int i = from; i < nlocal; ++i) all[i] = i;
  }
  factor_list(all.data(), nlocal, nlocal, dt, own);
}

// `contacts 1`: atom a's own sums change this step (its factors are formed again).
inline void mark_dirty(int a) {
  if (!g.is_dirty[a]) { g.is_dirty[a] = 1; g.dirty.push_back(a); }
}

// A bond that breaks between two formings of the factors: its shear dashpot leaves its atoms' sums now (at the
// bond's current normal), and their factors are formed again.
void own_remove(int i, int j, double cs, Vec n, double ai, double aj, double dt) {
  const double pt[6] = {cs * (1 - n.x * n.x), -cs * n.x * n.y, -cs * n.x * n.z, cs * (1 - n.y * n.y),
                        -cs * n.y * n.z, cs * (1 - n.z * n.z)};
  for (int pass = 0; pass < 2; ++pass) {
    const int atom_k = pass ? j : i;
    const double a = pass ? aj : ai;
    double *o = g.own.data() + 15 * (size_t)atom_k;
    for (int p = 0; p < 6; ++p) { o[p] -= pt[p]; o[9 + p] -= a * a * pt[p]; }
    o[6] -= cs * a * n.x; o[7] -= cs * a * n.y; o[8] -= cs * a * n.z;
    if (g.contacts) mark_dirty(atom_k);  // formed from ownc after the bond pass
    else factor_atom(atom_k, dt, g.own.data());
  }
}

// List the pairs that can touch (Near) from pair gran's neighbour list: a bonded pair's shear history goes to its
// bond (found through the bonds of the pair's lower atom), the others to Near.
void list_near(int nlocal, double margin) {
  Atom *atom = g.lmp->atom;
  Pair *pair = g.lmp->force->pair;
  NeighList *list = pair ? pair->list : nullptr, *hist = pair ? pair->listgranhistory : nullptr;
  if (!list || !hist) die("calib_bond: contacts needs pair_style gran with tangential history");
  Near &nr = g.near;
  Bonds &b = g.b;
  for (auto *v : {&nr.i, &nr.j}) v->clear();
  nr.h.clear();
  std::fill(b.h.begin(), b.h.end(), nullptr);
  std::vector<int> first(nlocal + 1, 0), of(b.size());  // the bonds of each lower atom (CSR)
  for (size_t k = 0; k < b.size(); ++k) ++first[std::min(b.i[k], b.j[k]) + 1];
  for (int a = 0; a < nlocal; ++a) first[a + 1] += first[a];
  std::vector<int> fill(first.begin(), first.end() - 1);
  for (size_t k = 0; k < b.size(); ++k) of[fill[std::min(b.i[k], b.j[k])]++] = (int)k;
  const double *__restrict X = atom->x[0], *__restrict R = atom->radius;
  for (int ii = 0; ii < list->inum; ++ii) {
    const int i = list->ilist[ii];
    const int *jlist = list->firstneigh[i];
    const Vec xi = load(X + 3 * i);
    for (int jj = 0; jj < list->numneigh[i]; ++jj) {
      const int j = jlist[jj] & NEIGHMASK;
      const Vec d = xi - load(X + 3 * j);
      const double reach = R[i] + R[j] + margin;
      if (dot(d, d) >= reach * reach) continue;
      if (j >= nlocal) die("calib_bond: contacts with ghost atoms (run serial, boundary f f f)");
      const double *h = hist->firstdouble[i] + 3 * jj;
      const int lo = std::min(i, j), hi = std::max(i, j);
      int bond = -1;
      for (int q = first[lo]; q < first[lo + 1] && bond < 0; ++q)
        if (std::max(b.i[of[q]], b.j[of[q]]) == hi) bond = of[q];
      if (bond >= 0) { b.h[bond] = h; continue; }
      nr.i.push_back(i); nr.j.push_back(j); nr.h.push_back(h);
    }
  }
  nr.x0.assign(X, X + 3 * (size_t)nlocal);
  nr.stamp = g.lmp->neighbor->ncalls;
  nr.nlocal = nlocal;
}

// `contacts 1`: list the pairs that can touch again when LIGGGHTS rebuilt its list, the atoms changed or one moved
// skin/4 since they were listed; empty this step's links.  Before the bond pass, which tests the bonded pairs.
void update_near(int nlocal) {
  const double *__restrict X = g.lmp->atom->x[0];
  Near &nr = g.near;
  const double margin = 0.5 * g.lmp->neighbor->skin, moved2 = 0.25 * margin * margin;
  bool relist = g.lmp->neighbor->ncalls != nr.stamp || nlocal != nr.nlocal;
  for (int q = 0; !relist && q < nlocal; ++q) {
    const double dx = X[3 * q] - nr.x0[3 * q], dy = X[3 * q + 1] - nr.x0[3 * q + 1], dz = X[3 * q + 2] - nr.x0[3 * q + 2];
    relist = dx * dx + dy * dy + dz * dz > moved2;
  }
  if (relist) list_near(nlocal, margin);
  g.c.clear();
  g.c.reserve(g.b.size());
}

// A ball-ball contact's shear dashpot acts (LIGGGHTS applies it) while the pair touches and sticks: kt |shear| <=
// mu |Fn|, Fn = kn dn - gamman meff vn (vn: the normal velocity of j from i; the shear history as the pair left it),
// tested squared (no root).
inline bool sticks(double dn, double meff, double vn, const double *sh) {
  const double fn = g.ckn * dn - g.cgn * meff * vn;
  return (dn > 0) & (g.ckt * g.ckt * (sh[0] * sh[0] + sh[1] * sh[1] + sh[2] * sh[2]) <= g.cmu * g.cmu * (fn * fn));
}

// `contacts 1` (see the header): the block's bonded pairs that touch and stick this step, from pass 1's distance and
// normal velocity.  A bonded pair's contact point, Ri - dn/2 from i, is the bond's ((d + Ri - Rj)/2) and its normal
// the bond's, so its shear dashpot cgt meff joins the bond's link (cc; csw = cs + cc, the sweeps' dashpot) at the
// geometry C's bond part was formed with.
void bonded_contacts(const Scratch &s, size_t k0, int m) {
  Bonds &b = g.b;
  static const double none[3] = {0.0, 0.0, 0.0};  // a pair that cannot touch: no history
  const double ckn = g.ckn, cgn = g.cgn, ckt2 = g.ckt * g.ckt, cmu2 = g.cmu * g.cmu, cgt = g.cgt;
  const double *const *__restrict H = b.h.data() + k0;
  const double *__restrict rsum = b.rsum.data() + k0, *__restrict meff = b.meff.data() + k0;
  const float *__restrict cs = b.cs.data() + k0, *__restrict ccs = b.ccs.data() + k0;
  float *__restrict cc = b.cc.data() + k0, *__restrict csw = b.csw.data() + k0;
  size_t kept = 0;
  for (int q = 0; q < m; ++q) {  // branch-free: whether a bonded pair touches flips from step to step
    const double dn = rsum[q] - s.dist[q];
    const double *sh = H[q] ? H[q] : none;
    const double fn = ckn * dn - cgn * meff[q] * s.vn[q];
    const bool on = (dn > 0) & (ckt2 * (sh[0] * sh[0] + sh[1] * sh[1] + sh[2] * sh[2]) <= cmu2 * (fn * fn));
    const float c = on ? (float)(cgt * meff[q]) : 0.0f;
    kept += on;
    cc[q] = c;
    csw[q] = cs[q] + c;
    if (c != ccs[q]) g.flipped.push_back((unsigned)(k0 + q));
  }
  g.bonded_links += kept;
}

// Add bond k's contact dashpot c (a change of it) to its atoms' own sums acc, at the bond's formed geometry (as
// own_shear).
void own_bonded_one(double *__restrict acc, size_t k, double c) {
  const Bonds &b = g.b;
  const double nx = b.onx[k], ny = b.ony[k], nz = b.onz[k];
  const double pt[6] = {c * (1 - nx * nx), -c * nx * ny, -c * nx * nz, c * (1 - ny * ny), -c * ny * nz,
                        c * (1 - nz * nz)};
  for (int pass = 0; pass < 2; ++pass) {
    const double a = pass ? b.oaj[k] : b.oai[k];
    double *o = acc + 15 * (size_t)(pass ? b.j[k] : b.i[k]);
    for (int p = 0; p < 6; ++p) { o[p] += pt[p]; o[9 + p] += a * a * pt[p]; }
    o[6] += c * a * nx; o[7] += c * a * ny; o[8] += c * a * nz;
  }
}

// The bonded pairs' sticking contacts in ownb: summed afresh when the bonds' sums were formed (their geometry moved),
// else changed by the bonds whose contact started or stopped sticking this step (flipped); ccs then equals cc.
void own_bonded(int nlocal, bool form) {
  Bonds &b = g.b;
  if (form) {
    g.ownb.assign(15 * (size_t)nlocal, 0.0);
    for (size_t k = 0; k < b.size(); ++k)
      if (b.cc[k] != 0.0f) own_bonded_one(g.ownb.data(), k, b.cc[k]);
    b.ccs = b.cc;
  } else {
    for (unsigned k : g.flipped) {
      own_bonded_one(g.ownb.data(), k, (double)b.cc[k] - (double)b.ccs[k]);
      b.ccs[k] = b.cc[k];
      mark_dirty(b.i[k]);
      mark_dirty(b.j[k]);
    }
  }
  g.flipped.clear();
}

// `contacts 1` (see the header): this step's sticking unbonded ball-ball contacts (pair gran's half list: each pair
// once; its shear history 3 values per neighbour), into g.c, from the pairs that can touch (Near).
void gather_contacts() {
  Atom *atom = g.lmp->atom;
  const double *__restrict X = atom->x[0], *__restrict V = atom->v[0], *__restrict R = atom->radius;
  const double *__restrict RM = atom->rmass;
  const Near &nr = g.near;
  Links &c = g.c;
  c.reserve(c.size() + nr.i.size());
  for (size_t k = 0; k < nr.i.size(); ++k) {
    const int i = nr.i[k], j = nr.j[k];
    const Vec d = load(X + 3 * j) - load(X + 3 * i);
    const double r = norm(d), dn = R[i] + R[j] - r, meff = RM[i] * RM[j] / (RM[i] + RM[j]);
    const Vec n = (1.0 / r) * d;  // from i to j
    const bool keep = sticks(dn, meff, dot(load(V + 3 * j) - load(V + 3 * i), n), nr.h[k]);
    c.put(keep, i, j, n.x, n.y, n.z, R[i] - 0.5 * dn, -(R[j] - 0.5 * dn), g.cgt * meff);
  }
}

// Add the links of g.c to the own sums acc (as own_shear the bonds').
void own_links(double *__restrict acc) {
  const Links &c = g.c;
  for (size_t k = 0; k < c.size(); ++k) {
    const double cs = c.cs[k], nx = c.nx[k], ny = c.ny[k], nz = c.nz[k];
    const double pt[6] = {cs * (1 - nx * nx), -cs * nx * ny, -cs * nx * nz, cs * (1 - ny * ny), -cs * ny * nz,
                          cs * (1 - nz * nz)};
    for (int pass = 0; pass < 2; ++pass) {
      const double a = pass ? c.aj[k] : c.ai[k];
      double *o = acc + 15 * (size_t)(pass ? c.j[k] : c.i[k]);
      for (int p = 0; p < 6; ++p) { o[p] += pt[p]; o[9 + p] += a * a * pt[p]; }
      o[6] += cs * a * nx; o[7] += cs * a * ny; o[8] += cs * a * nz;
    }
  }
}

// Pass 2 of a block of m bonds (BI, BJ from its first): add each bond's scratch rows onto its atoms in bond order.
// Bonds are sorted by their first atom (refresh_indices), so atom i's share is summed in registers and stored once
// per group.  Atom j gets (fj, tj); atom i gets ti and, with OWN_FI, its own force row fi (a Jacobi sweep's rows),
// else -fj (Newton's third law, the bond forces).
template <bool OWN_FI>
void scatter_rows(const Scratch &s, const int *BI, const int *BJ, int m, double *__restrict F, double *__restrict T) {
  int cur = BI[0];
  Row af = zero_row(), at = zero_row();  // atom i's share, summed over its group of bonds
  for (int q = 0; q < m; ++q) {
    const int i = BI[q], j = BJ[q];
    const Row f = load_row(s.fj[q]);
    add3(F + 3 * j, f);
    add3(T + 3 * j, load_row(s.tj[q]));
    if (i != cur) {
      add3(F + 3 * cur, af);
      add3(T + 3 * cur, at);
      cur = i;
      af = at = zero_row();
    }
    af = OWN_FI ? af + load_row(s.fi[q]) : af - f;
    at = at + load_row(s.ti[q]);
  }
  add3(F + 3 * cur, af);
  add3(T + 3 * cur, at);
}

// z = D^-1 (f, t) for every atom, D = M + dt C_ii its own block (no bonds: M), from its factors.
void own_solve(const double *__restrict F, const double *__restrict T, double *__restrict ZV, double *__restrict ZW,
               int nlocal) {
  const double *__restrict f = g.fac.data();
  const size_t n = (size_t)nlocal;
  for (int i = 0; i < nlocal; ++i) {
    const Sym3 Ai{f[i], f[n + i], f[2 * n + i], f[3 * n + i], f[4 * n + i], f[5 * n + i]};
    const Sym3 Si{f[9 * n + i], f[10 * n + i], f[11 * n + i], f[12 * n + i], f[13 * n + i], f[14 * n + i]};
    const Vec bb{f[6 * n + i], f[7 * n + i], f[8 * n + i]}, fv = load(F + 3 * i);
    const Vec zr = Si * (load(T + 3 * i) - cross(bb, Ai * fv));
    const Vec zt = Ai * (fv + cross(bb, zr));
    ZV[3 * i] = zt.x; ZV[3 * i + 1] = zt.y; ZV[3 * i + 2] = zt.z;
    ZW[3 * i] = zr.x; ZW[3 * i + 1] = zr.y; ZW[3 * i + 2] = zr.z;
  }
}

struct SweepArgs {
  const double *ZV, *ZW;
  const int *BI, *BJ;
  const float *NX, *NY, *NZ, *AI, *AJ, *CS;
  double dt;
};

// One sweep's bond rows (`sweeps J`): bond k couples i and j by -P_i^T K P_j, K = dt cs Pt, P = [I, -a [n]x] at the
// geometry C was formed with, so y_i gains P_i^T K P_j z_j = (k_j, a_i n x k_j), k_j = K (v_j + a_j w_j x n), and
// y_j the same with i and j swapped.  Written once for SIMD vectors of W bonds, as pass1_block.
template <class S>
int sweep_block(const SweepArgs &A, Scratch &s, size_t k0, int q0, int m) {
  typedef typename S::V V;
  const int mw = q0 + ((m - q0) & ~(S::W - 1));
  for (int q = q0; q < mw; q += S::W) {
    const size_t k = k0 + q;
    const V nx = S::ldf(A.NX + k), ny = S::ldf(A.NY + k), nz = S::ldf(A.NZ + k);
    const V ai = S::ldf(A.AI + k), aj = S::ldf(A.AJ + k), c = A.dt * S::ldf(A.CS + k);
    V vix, viy, viz, wix, wiy, wiz, vjx, vjy, vjz, wjx, wjy, wjz;
    S::load3(A.ZV, A.BI + k, vix, viy, viz);
    S::load3(A.ZW, A.BI + k, wix, wiy, wiz);
    S::load3(A.ZV, A.BJ + k, vjx, vjy, vjz);
    S::load3(A.ZW, A.BJ + k, wjx, wjy, wjz);
    const V pix = vix + ai * (wiy * nz - wiz * ny), piy = viy + ai * (wiz * nx - wix * nz),
            piz = viz + ai * (wix * ny - wiy * nx);
    const V pjx = vjx + aj * (wjy * nz - wjz * ny), pjy = vjy + aj * (wjz * nx - wjx * nz),
            pjz = vjz + aj * (wjx * ny - wjy * nx);
    const V pin = pix * nx + piy * ny + piz * nz, pjn = pjx * nx + pjy * ny + pjz * nz;
    const V kix = c * (pix - pin * nx), kiy = c * (piy - pin * ny), kiz = c * (piz - pin * nz);
    const V kjx = c * (pjx - pjn * nx), kjy = c * (pjy - pjn * ny), kjz = c * (pjz - pjn * nz);
    S::rows(s.fi + q, kjx, kjy, kjz);
    S::rows(s.ti + q, ai * (ny * kjz - nz * kjy), ai * (nz * kjx - nx * kjz), ai * (nx * kjy - ny * kjx));
    S::rows(s.fj + q, kix, kiy, kiz);
    S::rows(s.tj + q, aj * (ny * kiz - nz * kiy), aj * (nz * kix - nx * kiz), aj * (nx * kiy - ny * kix));
  }
  return mw;
}

// One Jacobi sweep on (M + dt C) z = F: y = F - dt C_off z over the bonds, then z <- D^-1 y atom by atom.
void jacobi_sweep(const double *__restrict F, const double *__restrict T, int nlocal, double dt) {
  const Bonds &b = g.b;
  double *__restrict YV = g.yv.data(), *__restrict YW = g.yw.data();
  std::memcpy(YV, F, sizeof(double) * 3 * (size_t)nlocal);
  std::memcpy(YW, T, sizeof(double) * 3 * (size_t)nlocal);
  const SweepArgs sa{g.zv.data(), g.zw.data(), b.i.data(), b.j.data(), b.onx.data(), b.ony.data(), b.onz.data(),
                     b.oai.data(), b.oaj.data(), (g.contacts ? b.csw : b.cs).data(), dt};
  Scratch &s = scratch;
  const size_t nb = b.size();
  for (size_t k0 = 0; k0 < nb; k0 += BLOCK) {
    const int m = (int)std::min<size_t>(BLOCK, nb - k0);
    sweep_block<Simd1>(sa, s, k0, sweep_block<SimdN>(sa, s, k0, 0, m), m);
    scatter_rows<true>(s, b.i.data() + k0, b.j.data() + k0, m, YV, YW);
  }
  const Links &c = g.c;
  const SweepArgs ca{g.zv.data(), g.zw.data(), c.i.data(), c.j.data(), c.nx.data(), c.ny.data(), c.nz.data(),
                     c.ai.data(), c.aj.data(), c.cs.data(), dt};
  for (size_t k0 = 0; k0 < c.size(); k0 += BLOCK) {
    const int m = (int)std::min<size_t>(BLOCK, c.size() - k0);
    sweep_block<Simd1>(ca, s, k0, sweep_block<SimdN>(ca, s, k0, 0, m), m);
    scatter_rows<true>(s, c.i.data() + k0, c.j.data() + k0, m, YV, YW);
  }
  own_solve(YV, YW, g.z2v.data(), g.z2w.data(), nlocal);
  g.zv.swap(g.z2v);
  g.zw.swap(g.z2w);
}

// F' = M (M + dt C)^-1 F for every atom (see the header): z = D^-1 F from each atom's own block, then `sweeps` Jacobi
// sweeps over its neighbours' part; torques come out divided by S as with `spin S` alone (nve/sphere then turns the
// atom as if its inertia were S I).
void implicit_shear(double *__restrict F, double *__restrict T, int nlocal, double dt) {
  Atom *atom = g.lmp->atom;
  const size_t n3 = 3 * (size_t)nlocal;
  for (auto *v : {&g.zv, &g.zw}) v->resize(n3);
  if (g.sweeps) for (auto *v : {&g.z2v, &g.z2w, &g.yv, &g.yw}) v->resize(n3);
  own_solve(F, T, g.zv.data(), g.zw.data(), nlocal);
  for (int sweep = 0; sweep < g.sweeps; ++sweep) jacobi_sweep(F, T, nlocal, dt);
  const double *__restrict ZV = g.zv.data(), *__restrict ZW = g.zw.data();
  for (int i = 0; i < nlocal; ++i) {
    const double m = atom->rmass[i], r = atom->radius[i], inert = 0.4 * m * r * r;
    for (int p = 0; p < 3; ++p) { F[3 * i + p] = m * ZV[3 * i + p]; T[3 * i + p] = inert * ZW[3 * i + p]; }
  }
}

// Ductile bonds: every bond of the block flagged in s.broken (a strength reached) is returned onto its strength
// surface (see the header) and its rows recomputed from the corrected state; it stays flagged only if its
// accumulated plastic excess reached the ductility.  Returns whether any bond of the block breaks.
int yield_block(const Pass1Args &pa, Scratch &s, size_t k0, int m) {
  Bonds &b = g.b;
  Pass1Args again = pa;
  again.adv = 0.0;  // re-apply the corrected state: rows only
  int any = 0;
  for (int q = 0; q < m; ++q) {
    uint64_t &word = s.broken[q >> 6];
    const uint64_t bit = (uint64_t)1 << (q & 63);
    if (!(word & bit)) continue;
    const size_t k = k0 + q;
    const double ten = b.tenA[k], coh = b.cohA[k], q4 = b.rbm[k];
    double fn = s.fn[q];
    const double mb = norm({b.mbx[k], b.mby[k], b.mbz[k]});
    const double sig = fn + mb * q4;
    double excess = 0;
    if (sig > ten) {
      const double fn_new = fn > 0 ? fn * ten / sig : fn;
      const double mscale = mb > 0 ? (fn > 0 ? ten / sig : (ten - fn) / (mb * q4)) : 1.0;
      b.d0[k] += (fn - fn_new) / b.knA[k];
      b.mbx[k] *= mscale; b.mby[k] *= mscale; b.mbz[k] *= mscale;
      excess += (sig - ten) / ten;
      fn = fn_new;
    }
    const double coh_eff = coh - g.tan_fa * fn;
    const double tau = norm({b.fsx[k], b.fsy[k], b.fsz[k]}) + std::fabs(b.mt[k]) * q4 * 0.5;
    if (coh_eff > 0 && tau > coh_eff) {
      const double sc = coh_eff / tau;
      b.fsx[k] *= sc; b.fsy[k] *= sc; b.fsz[k] *= sc; b.mt[k] *= sc;
      excess += (tau - coh_eff) / coh;
    }
    b.ep[k] += excess;
    if (coh_eff <= 0 || b.ep[k] >= g.duct) { any = 1; continue; }  // breaks: pass 2 records it
    word &= ~bit;
    pass1_block<Simd1>(again, s, k0, q, q + 1);  // this bond's rows (and fn) from the corrected state
  }
  return any;
}

// `calib_bond check_own` (tests): ownc and the factors kept between steps against the same summed afresh over every
// bond and link and formed for every atom; the largest difference, relative to each atom's largest entry, goes to
// g.own_check (printed at exit).
void check_own(int nlocal, double dt) {
  const size_t n = (size_t)nlocal;
  std::vector<double> ob(15 * n, 0.0), oc(15 * n), fac(15 * n);
  const Bonds &b = g.b;
  for (size_t k = 0; k < b.size(); ++k)
    if (b.cc[k] != 0.0f) own_bonded_one(ob.data(), k, b.cc[k]);
  for (size_t p = 0; p < 15 * n; ++p) oc[p] = g.own[p] + ob[p];
  own_links(oc.data());
  Atom *atom = g.lmp->atom;
  for (size_t i = 0; i < n; ++i) {
    const double m = atom->rmass[i], r = atom->radius[i];
    double v[15], so = 0, sf = 0, dof = 0, dff = 0;
    factors<double>(m, g.spin * (0.4 * m * r * r), dt, oc.data() + 15 * i, v);
    for (int p = 0; p < 15; ++p) {
      so = std::max(so, std::fabs(oc[15 * i + p]));
      dof = std::max(dof, std::fabs(oc[15 * i + p] - g.ownc[15 * i + p]));
      sf = std::max(sf, std::fabs(v[p]));
      dff = std::max(dff, std::fabs(v[p] - g.fac[p * n + i]));
    }
    if (so > 0) g.own_check = std::max(g.own_check, dof / so);
    if (sf > 0) g.own_check = std::max(g.own_check, dff / sf);
  }
  ++g.own_checked;
}

// ownc = own + ownb + this step's other contacts' sums, and the atoms' factors from it: every atom's when the
// bonds' sums were formed, else only those of the atoms whose sums changed (dirty: a bonded pair's contact started
// or stopped sticking, a bond broke, an atom has links this step or had them the step before).
void own_contacts(int nlocal, double dt, bool form) {
  const size_t n = 15 * (size_t)nlocal;
  const double *__restrict a = g.own.data(), *__restrict c = g.ownb.data();
  double *__restrict o = g.ownc.data();
  const Links &L = g.c;
  if (form) {
    g.ownc.resize(n);
    o = g.ownc.data();
    for (size_t p = 0; p < n; ++p) o[p] = a[p] + c[p];
    own_links(o);
    factor_all(nlocal, dt, o);
  } else {
    for (int q : g.linked) mark_dirty(q);
    for (size_t k = 0; k < L.size(); ++k) { mark_dirty(L.i[k]); mark_dirty(L.j[k]); }
    for (int q : g.dirty)
      for (int p = 0; p < 15; ++p) o[15 * (size_t)q + p] = a[15 * (size_t)q + p] + c[15 * (size_t)q + p];
    own_links(o);
    factor_list(g.dirty.data(), (int)g.dirty.size(), nlocal, dt, o);
    if (g.check_on) check_own(nlocal, dt);
  }
  for (int q : g.dirty) g.is_dirty[q] = 0;
  g.dirty.clear();
  g.linked.clear();
  for (size_t k = 0; k < L.size(); ++k) { g.linked.push_back(L.i[k]); g.linked.push_back(L.j[k]); }
}

// Force assembly and break check for every intact bond.  advance=false re-applies the state (setup call, same step).
void bond_callback(void *, bigint step, int nlocal, int *, double **x, double **fext) {
  auto t0 = std::chrono::steady_clock::now();
  Atom *atom = g.lmp->atom;
  double **v = atom->v, **omega = atom->omega, **torque = atom->torque;
  const double dt = g.lmp->update->dt;
  if (g.exact && dt != g.exact_dt) die("calib_bond: exact dashpots need the timestep they were formed with");
  const bool advance = step != g.last_step;
  g.last_step = step;
  const double time = g.lmp->update->atime + (step - g.lmp->update->atimestep) * dt;
  if (g.lmp->neighbor->ncalls != g.index_stamp || nlocal != g.index_nlocal) {
    refresh_indices(atom, step, time);
    g.index_stamp = g.lmp->neighbor->ncalls;
    g.index_nlocal = nlocal;
  }
  // The bond forces go straight into atom->f (as the torques into atom->torque), so the fix's own array, which it
  // adds to f after this call, is kept at zero: cleared whenever it may hold anything else (new array or size).
  if (nlocal && (fext[0] != g.fext_zeroed || nlocal != g.fext_nlocal)) {
    std::memset(fext[0], 0, sizeof(double) * 3 * (size_t)nlocal);
    g.fext_zeroed = fext[0];
    g.fext_nlocal = nlocal;
  }
  Bonds &b = g.b;
  // LAMMPS per-atom arrays are contiguous behind their row pointers: index them flat
  const double *__restrict X = nlocal ? x[0] : nullptr, *__restrict V = nlocal ? v[0] : nullptr;
  const double *__restrict W = nlocal ? omega[0] : nullptr, *__restrict R = atom->radius;
  double *__restrict F = nlocal ? atom->f[0] : nullptr, *__restrict T = nlocal ? torque[0] : nullptr;
  const int *__restrict BI = b.i.data(), *__restrict BJ = b.j.data();
  const double *__restrict d0 = b.d0.data();
  const float *__restrict knA = b.knA.data(), *__restrict ksA = b.ksA.data(), *__restrict rb2 = b.rb2.data();
  const float *__restrict rbm = b.rbm.data(), *__restrict cn = b.cn.data(), *__restrict cs = b.cs.data();
  const float *__restrict tenA = b.tenA.data(), *__restrict cohA = b.cohA.data(), *__restrict DR = b.dr.data();
  double *__restrict FSX = b.fsx.data(), *__restrict FSY = b.fsy.data(), *__restrict FSZ = b.fsz.data();
  double *__restrict MBX = b.mbx.data(), *__restrict MBY = b.mby.data(), *__restrict MBZ = b.mbz.data();
  double *__restrict MT = b.mt.data();
  Scratch &s = scratch;
  broken_now.clear();
  unbonded.clear();
  g.flipped.clear();
  const size_t nb = b.size();
  const double adv = advance ? 1.0 : 0.0;
  // implicit: the atoms' own shear-dashpot sums and factors are formed on the setup call, every own_every steps and
  // whenever the atoms were renumbered; a bond that breaks in between leaves them at once (own_remove).  Between
  // formings C lags the bonds' turning, by own_every steps at most.
  const bool form = g.implicit && (!advance || step - g.own_step >= g.own_every || !g.own_valid ||
                                   g.own_nlocal != nlocal || g.own_dt != dt);
  const Pass1Args pa{X, V, W, BI, BJ, d0, knA, ksA, rb2, rbm, cn, cs, tenA, cohA, DR,
                     FSX, FSY, FSZ, MBX, MBY, MBZ, MT, dt, adv, g.tan_fa, form, g.contacts};
  if (g.contacts) { update_near(nlocal); g.bonded_links = 0; }
  if (form) {
    if (g.contacts) {
      g.is_dirty.assign(nlocal, 0);
      g.dirty.clear();
    }
    g.own.assign(15 * (size_t)nlocal, 0.0);
    g.fac.resize(15 * (size_t)nlocal);
    g.own_step = step; g.own_nlocal = nlocal; g.own_dt = dt; g.own_valid = true;
  }
  for (size_t k0 = 0; k0 < nb; k0 += BLOCK) {
    const int m = (int)std::min<size_t>(BLOCK, nb - k0);
    for (int w = 0; w < BLOCK / 64; ++w) s.broken[w] = 0;
    // pass 1: per-bond physics, no aliasing stores; W bonds per SIMD vector, then the tail one by one
    pass1(pa, s, k0, m);
    // pass 2: record the (rare) breaks of this block and zero their forces, then scatter onto the atoms in bond
    // order (scatter_rows).
    int any = 0;
    for (int w = 0; w < BLOCK / 64; ++w) any |= s.broken[w] != 0;
    if (any && g.duct > 0) any = yield_block(pa, s, k0, m);  // yielding bonds carry their strength; some break
    if (any) {
      for (int q = 0; q < m; ++q) {
        if (!((s.broken[q >> 6] >> (q & 63)) & 1)) continue;
        const size_t k = k0 + q;
        const int i = BI[k], j = BJ[k];
        const Vec xi = load(X + 3 * i), xj = load(X + 3 * j);
        const Vec d = xj - xi;
        const double dist = norm(d);
        const Vec c = xi + ((R[i] + 0.5 * (dist - R[i] - R[j])) / dist) * d;
        if (b.cross[k]) --g.intact_cross;
        const double fs_mag = norm({FSX[k], FSY[k], FSZ[k]}), mb_mag = norm({MBX[k], MBY[k], MBZ[k]});
        const double sigA = s.fn[q] + mb_mag * rbm[k], tauA = fs_mag + std::fabs(MT[k]) * rbm[k] * 0.5;
        const double cohA_eff = cohA[k] - g.tan_fa * s.fn[q];  // shear strength under the bond's normal stress
        if (g.breaks)
          std::fprintf(g.breaks, "%ld,%.9g,%d,%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n", (long)step, time, b.t1[k],
                       b.t2[k], sigA / tenA[k] >= tauA / cohA_eff ? "tension" : "shear", c.x, c.y, c.z,
                       sigA / b.A[k], tauA / b.A[k], s.fn[q], fs_mag);
        if (g.implicit && !form) own_remove(i, j, cs[k], (1.0 / dist) * d, 0.5 * (dist + DR[k]), -0.5 * (dist - DR[k]), dt);
        broken_now.push_back(k);
        for (int c3 = 0; c3 < 4; ++c3) s.fj[q][c3] = s.tj[q][c3] = s.ti[q][c3] = 0.0;  // no force at the break
      }
    }
    if (form) own_shear(s, k0, m, cs);
    if (g.contacts) bonded_contacts(s, k0, m);  // after own_shear: a forming step's geometry
    scatter_rows<false>(s, BI + k0, BJ + k0, m, F, T);
  }
  if (g.contacts) own_bonded(nlocal, form);
  for (size_t r = broken_now.size(); r-- > 0;) {  // descending: pending indices stay put
    const size_t k = broken_now[r];
    if (g.contacts && b.ccs[k] != 0.0f) {  // leaves ownb
      own_bonded_one(g.ownb.data(), k, -(double)b.ccs[k]);
      if (!form) { mark_dirty(b.i[k]); mark_dirty(b.j[k]); }
    }
    if (g.contacts && b.h[k]) {  // its contact stays: this step a link of its own, then one of Near's pairs
      unbonded.push_back({b.i[k], b.j[k], b.h[k]});
      g.c.put(b.cc[k] > 0, b.i[k], b.j[k], b.onx[k], b.ony[k], b.onz[k], b.oai[k], b.oaj[k], b.cc[k]);
    }
    b.remove(k);
  }
  if (advance) g.bond_steps += (double)nb;
  if (g.local_alpha > 0) local_damping(F, V, T, W, 3 * nlocal, g.local_alpha);
  if (g.contacts) {  // the bonds' sums plus this step's contacts', and every atom's factors from them
    gather_contacts();
    for (const Unbonded &u : unbonded) { g.near.i.push_back(u.i); g.near.j.push_back(u.j); g.near.h.push_back(u.h); }
    own_contacts(nlocal, dt, form);
    if (advance) g.contact_links += (double)(g.c.size() + g.bonded_links);
  } else if (form) factor_all(nlocal, dt, g.own.data());
  if (g.implicit) implicit_shear(F, T, nlocal, dt);
  else if (g.spin != 1) {
    const double inv = 1.0 / g.spin;
    for (int q = 0; q < 3 * nlocal; ++q) T[q] *= inv;
  }

  if (g.dump && advance && g.dump_every > 0 && step % g.dump_every == 0) {
    for (size_t k = 0; k < b.size(); ++k) {
      const int i = b.i[k], j = b.j[k];
      const double dist = norm(load(x[j]) - load(x[i]));
      const double fn = b.knA[k] * (dist - b.d0[k]);
      std::fprintf(g.dump, "%ld,%d,%d,%.12g,%.12g,%.12g,%.12g,%.12g,%.12g\n", (long)step, b.t1[k], b.t2[k], dist,
                   fn, norm({b.fsx[k], b.fsy[k], b.fsz[k]}), b.mt[k], norm({b.mbx[k], b.mby[k], b.mbz[k]}), b.A[k]);
    }
  }
  g.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::vector<std::string> split(const std::string &line) {
  std::istringstream is(line);
  std::vector<std::string> w;
  std::string s;
  while (is >> s) w.push_back(s);
  return w;
}

double num(const std::vector<std::string> &w, size_t k, const std::string &what) {
  if (k >= w.size()) die("calib command: missing value for " + what);
  char *end = nullptr;
  double val = std::strtod(w[k].c_str(), &end);
  if (*end != '\0') die("calib command: '" + w[k] + "' is not a number for " + what);
  return val;
}

void bond_create(LAMMPS *lmp, const std::vector<std::string> &w) {
  if (w.size() < 3) die("calib_bond create needs a fix ID");
  if (g.created) die("calib_bond create: bonds already created (bonds form once)");
  if (lmp->comm->nprocs != 1) die("calib_bond runs on one process only (run one serial engine per core)");
  if (lmp->atom->map_style == 0) die("calib_bond create needs 'atom_modify map array' before the box is defined");
  const int ifix = lmp->modify->find_fix(w[2].c_str());
  if (ifix < 0) die("calib_bond create: no fix with ID " + w[2]);
  FixExternal *fe = dynamic_cast<FixExternal *>(lmp->modify->fix[ifix]);
  if (!fe) die("calib_bond create: fix " + w[2] + " is not a fix external");
  double gap = 0, rmul = 0.5, kn = -1, ks = -1, ten = -1, coh = -1, betan = 0, betas = 0, cut_x = NAN;
  double shell_r = INFINITY, shell_k = 1, shell_s = 1, axial_k = 1, axial_s = 1;
  for (size_t k = 3; k < w.size(); k += 2) {
    const std::string &key = w[k];
    const double val = num(w, k + 1, key);
    if (key == "gap") gap = val;
    else if (key == "rmul") rmul = val;
    else if (key == "kn") kn = val;
    else if (key == "ks") ks = val;
    else if (key == "ten") ten = val;
    else if (key == "coh") coh = val;
    else if (key == "betan") betan = val;
    else if (key == "betas") betas = val;
    else if (key == "cut_x") cut_x = val;
    else if (key == "shell_r") shell_r = val;       // bonds whose midpoint is further than shell_r from the x axis
    else if (key == "shell_kmul") shell_k = val;    //   get stiffness x shell_kmul
    else if (key == "shell_smul") shell_s = val;    //   and strength x shell_smul (rind vs pith)
    else if (key == "axial_kmul") axial_k = val;    // anisotropy: multiplier 1 + (mul - 1) cos^2(angle to x axis)
    else if (key == "axial_smul") axial_s = val;
    else if (key == "local") g.local_alpha = val;   // local damping coefficient
    else if (key == "fa") g.tan_fa = std::tan(val * M_PI / 180.0);  // friction angle (degrees)
    else if (key == "duct") g.duct = val;           // ductility (plastic capacity in elastic-limit displacements)
    else if (key == "exact") g.exact = val != 0;    // exact dashpots on the bond's share of the masses
    else if (key == "spin") g.spin = val;           // rotational inertia multiplier
    else if (key == "implicit") {  // bond shear dashpots implicit in each atom's velocity, formed every val steps
      if (!(val >= 0 && val == std::floor(val))) die("calib_bond create: implicit takes a whole number of steps");
      g.implicit = val != 0;
      g.own_every = std::max(1, (int)val);
    }
    else if (key == "contacts") g.contacts = val != 0;  // implicit: contact shear dashpots too
    else if (key == "ckn") g.ckn = val;
    else if (key == "ckt") g.ckt = val;
    else if (key == "cgn") g.cgn = val;
    else if (key == "cgt") g.cgt = val;
    else if (key == "cmu") g.cmu = val;
    else if (key == "sweeps") {  // implicit: Jacobi sweeps over the neighbours' part of the shear-dashpot matrix
      if (!(val >= 0 && val == std::floor(val) && val <= 100)) die("calib_bond create: sweeps takes 0 .. 100");
      g.sweeps = (int)val;
    }
    else die("calib_bond create: unknown keyword " + key);
  }
  if (kn <= 0 || ks <= 0 || ten <= 0 || coh <= 0 || rmul <= 0 || gap < 0 || shell_k <= 0 || shell_s <= 0 ||
      axial_k <= 0 || axial_s <= 0 || !(g.local_alpha >= 0 && g.local_alpha < 1) || g.tan_fa < 0 || !(g.duct >= 0) || !(g.spin >= 1))
    die("calib_bond create: kn, ks, ten, coh, rmul and multipliers must be > 0, gap >= 0, duct >= 0, spin >= 1 "
        "and 0 <= local < 1");
  if (g.implicit && (g.exact || g.local_alpha > 0))
    die("calib_bond create: implicit shear dashpots go with neither exact dashpots nor local damping");
  if (g.sweeps && !g.implicit) die("calib_bond create: sweeps goes with implicit only");
  if (g.contacts && !g.implicit) die("calib_bond create: contacts goes with implicit only");
  if (g.contacts && !(g.ckn > 0 && g.ckt > 0 && g.cgn >= 0 && g.cgt >= 0 && g.cmu >= 0))
    die("calib_bond create: contacts needs ckn, ckt > 0 and cgn, cgt, cmu >= 0 (the deck's ball-ball contact)");
  if (g.contacts && (!lmp->force->pair_style || std::strncmp(lmp->force->pair_style, "gran", 4) != 0))
    die("calib_bond create: contacts needs pair_style gran (tangential history) defined before it");
  g.lmp = lmp;
  Atom *atom = lmp->atom;
  const int nlocal = atom->nlocal;
  double **x = atom->x;
  std::vector<int> order(nlocal);
  for (int i = 0; i < nlocal; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](int a, int b) { return x[a][0] < x[b][0]; });
  double rmax = 0;
  for (int i = 0; i < nlocal; ++i) rmax = std::max(rmax, atom->radius[i]);
  const double reach = 2 * rmax + gap;
  Bonds &B = g.b;
  for (int a = 0; a < nlocal; ++a) {
    const int i = order[a];
    for (int bidx = a + 1; bidx < nlocal; ++bidx) {
      const int j = order[bidx];
      if (x[j][0] - x[i][0] > reach) break;
      const Vec d = load(x[j]) - load(x[i]);
      const double dist = norm(d);
      const double ri = atom->radius[i], rj = atom->radius[j];
      if (dist - ri - rj > gap) continue;
      const Vec mid = 0.5 * (load(x[i]) + load(x[j]));
      const bool shell = std::sqrt(mid.y * mid.y + mid.z * mid.z) > shell_r;
      const double c2 = d.x * d.x / (dist * dist);
      const double kmul = (shell ? shell_k : 1.0) * (1.0 + (axial_k - 1.0) * c2);
      const double smul = (shell ? shell_s : 1.0) * (1.0 + (axial_s - 1.0) * c2);
      const double rb = rmul * std::min(ri, rj);
      const double A = M_PI * rb * rb, I = 0.25 * M_PI * std::pow(rb, 4);
      const double meff = atom->rmass[i] * atom->rmass[j] / (atom->rmass[i] + atom->rmass[j]);
      B.t1.push_back(atom->tag[i]);
      B.t2.push_back(atom->tag[j]);
      B.i.push_back(i);
      B.j.push_back(j);
      B.d0.push_back(dist);
      B.A.push_back(A);
      B.knA.push_back((float)(kmul * kn * A));
      B.ksA.push_back((float)(kmul * ks * A));
      B.rb2.push_back((float)(rb * rb));   // kn I = kn A Rb^2/4, ks J = 2 ks I = ks A Rb^2/2
      B.rbm.push_back((float)(A * rb / I));  // = 4/Rb
      B.cn.push_back((float)(2 * betan * std::sqrt(meff * kmul * kn * A)));
      B.cs.push_back((float)(2 * betas * std::sqrt(meff * kmul * ks * A)));
      B.tenA.push_back((float)(smul * ten * A));
      B.dr.push_back((float)(ri - rj));
      B.cohA.push_back((float)(smul * coh * A));
      for (auto *v : {&B.fsx, &B.fsy, &B.fsz, &B.mbx, &B.mby, &B.mbz}) v->push_back(0.0);
      B.mt.push_back(0.0);
      B.ep.push_back(0.0);
      B.cross.push_back(!std::isnan(cut_x) && (x[i][0] - cut_x) * (x[j][0] - cut_x) < 0);
    }
  }
  if (g.contacts) {  // the bonded pairs' contacts (their shear history: list_near)
    B.h.assign(B.size(), nullptr);
    for (size_t k = 0; k < B.size(); ++k) {
      const int i = B.i[k], j = B.j[k];
      B.rsum.push_back(atom->radius[i] + atom->radius[j]);
      B.meff.push_back(atom->rmass[i] * atom->rmass[j] / (atom->rmass[i] + atom->rmass[j]));
    }
  }
  if (g.contacts) for (auto *v : {&B.cc, &B.csw, &B.ccs}) v->assign(B.size(), 0.0f);
  if (g.sweeps || g.contacts)  // filled whenever C is formed (own_shear)
    for (auto *v : {&B.onx, &B.ony, &B.onz, &B.oai, &B.oaj}) v->assign(B.size(), 0.0f);
  if (g.exact) {  // c -> (m_b/dt)(1 - exp(-c dt/m_b)), m_b the bond's share of its atoms' relative masses
    const double dt = lmp->update->dt;
    std::vector<int> nb(nlocal, 0);
    for (size_t k = 0; k < B.size(); ++k) { ++nb[B.i[k]]; ++nb[B.j[k]]; }
    for (size_t k = 0; k < B.size(); ++k) {
      const int i = B.i[k], j = B.j[k];
      const double mi = atom->rmass[i], mj = atom->rmass[j], ri = atom->radius[i], rj = atom->radius[j];
      const double ai = 0.5 * (B.d0[k] + B.dr[k]), aj = 0.5 * (B.d0[k] - B.dr[k]);
      const double inv_n = nb[i] / mi + nb[j] / mj;
      const double Ii = 0.4 * g.spin * mi * ri * ri, Ij = 0.4 * g.spin * mj * rj * rj;
      const double inv_t = nb[i] * (1 / mi + ai * ai / Ii) + nb[j] * (1 / mj + aj * aj / Ij);
      B.cn[k] = (float)(-std::expm1(-B.cn[k] * dt * inv_n) / (dt * inv_n));
      B.cs[k] = (float)(-std::expm1(-B.cs[k] * dt * inv_t) / (dt * inv_t));
    }
    g.exact_dt = dt;
  }
  g.created = true;
  g.total = (long)B.size();
  g.intact_cross = 0;
  for (char c : B.cross) g.intact_cross += c;
  g.total_cross = g.intact_cross;
  g.last_step = lmp->update->ntimestep;  // the setup call of the next run must not advance the state
  g.index_stamp = -1;
  fe->set_callback(bond_callback, nullptr);
  std::printf("CALIB_BONDS total %ld cross %ld\n", g.total, g.intact_cross);
  std::printf("CALIB_KERNEL simd %d\n", SIMD_WIDTH);  // bonds per vector in pass 1 (1: scalar build)
  std::fflush(stdout);
}

FILE *open_out(const std::string &path, const char *header) {
  FILE *f = std::fopen(path.c_str(), "w");
  if (!f) die("cannot write " + path);
  std::fprintf(f, "%s\n", header);
  return f;
}

// Is there still a path of intact bonds from a particle with x < xl to one with x > xr?  (union-find)
bool connected_ends(LAMMPS *lmp, double xl, double xr) {
  Atom *atom = lmp->atom;
  const int nlocal = atom->nlocal;
  std::vector<int> parent(nlocal);
  for (int i = 0; i < nlocal; ++i) parent[i] = i;
  auto find = [&](int i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  const Bonds &b = g.b;
  for (size_t k = 0; k < b.size(); ++k) {
    const int i = atom->map(b.t1[k]), j = atom->map(b.t2[k]);
    if (i < 0 || j < 0 || i >= nlocal || j >= nlocal) continue;
    const int ri = find(i), rj = find(j);
    if (ri != rj) parent[ri] = rj;
  }
  std::vector<char> left(nlocal, 0);
  for (int i = 0; i < nlocal; ++i)
    if (atom->x[i][0] < xl) left[find(i)] = 1;
  for (int i = 0; i < nlocal; ++i)
    if (atom->x[i][0] > xr && left[find(i)]) return true;
  return false;
}

// Translational + rotational kinetic energy of every atom (solid spheres, I = S x 2/5 m r^2, S = `spin`), J.
double kinetic_energy(Atom *atom) {
  double ke = 0;
  for (int i = 0; i < atom->nlocal; ++i) {
    const double m = atom->rmass[i], r = atom->radius[i];
    const double *v = atom->v[i], *w = atom->omega[i];
    ke += 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 0.2 * g.spin * m * r * r * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  }
  return ke;
}

void calib_run(LAMMPS *lmp, const std::vector<std::string> &w) {
  const bigint nsteps = (bigint)num(w, 1, "calib_run NSTEPS");
  bigint every = 1000;
  std::string series, force_fix;
  double stop_frac = -1, xl = NAN, xr = NAN;
  bigint post_sever = 0;
  for (size_t k = 2; k < w.size(); k += 2) {
    if (k + 1 >= w.size()) die("calib_run: missing value for " + w[k]);
    if (w[k] == "every") every = (bigint)num(w, k + 1, "every");
    else if (w[k] == "series") series = w[k + 1];
    else if (w[k] == "force") force_fix = w[k + 1];
    else if (w[k] == "stop_frac") stop_frac = num(w, k + 1, "stop_frac");
    else if (w[k] == "post_sever") post_sever = (bigint)num(w, k + 1, "post_sever");
    else if (w[k] == "ends") {  // ends XL XR: the straw is severed when no bonded path joins x < XL to x > XR
      xl = num(w, k + 1, "ends XL");
      xr = num(w, k + 2, "ends XR");
      ++k;
    }
    else die("calib_run: unknown keyword " + w[k]);
  }
  if (every <= 0 || nsteps < 0 || post_sever < 0) die("calib_run: NSTEPS >= 0, every > 0, post_sever >= 0 required");
  Fix *ff = nullptr;
  if (!force_fix.empty()) {
    const int ifix = lmp->modify->find_fix(force_fix.c_str());
    if (ifix < 0) die("calib_run: no fix with ID " + force_fix);
    ff = lmp->modify->fix[ifix];
  }
  FILE *out = series.empty() ? nullptr : open_out(series, "step,time,natoms,intact,intact_cross,connected,fx,fy,fz,ke");
  double peak = 0;
  bigint done = 0, severed_at = -1;
  bool first = true;
  std::string reason = "stroke";
  while (done < nsteps) {
    const bigint n = std::min(every, nsteps - done);
    char cmd[128];
    std::snprintf(cmd, sizeof cmd, "run %ld pre %s post no", (long)n, first ? "yes" : "no");
    lmp->input->one(cmd);
    first = false;
    done += n;
    double f[3] = {0, 0, 0};
    if (ff) for (int c = 0; c < 3; ++c) f[c] = ff->compute_vector(c);
    const double time = lmp->update->atime + (lmp->update->ntimestep - lmp->update->atimestep) * lmp->update->dt;
    const bool have_ends = !std::isnan(xl);
    const int connected = have_ends ? (int)connected_ends(lmp, xl, xr) : -1;
    if (out) {
      std::fprintf(out, "%ld,%.9g,%ld,%ld,%ld,%d,%.9g,%.9g,%.9g,%.9g\n", (long)lmp->update->ntimestep, time,
                   (long)lmp->atom->natoms, (long)g.b.size(), g.intact_cross, connected, f[0], f[1], f[2],
                   kinetic_energy(lmp->atom));
      std::fflush(out);
    }
    if (g.breaks) std::fflush(g.breaks);
    if (!std::isfinite(f[0] + f[1] + f[2])) { reason = "nan"; break; }
    peak = std::max(peak, std::fabs(f[2]));
    const bool severed = have_ends ? connected == 0 : (g.total_cross > 0 && g.intact_cross == 0);
    if (severed && severed_at < 0) severed_at = done;
    if (stop_frac > 0 && severed && peak > 0 && std::fabs(f[2]) < stop_frac * peak) {
      reason = "severed";
      break;
    }
    if (post_sever > 0 && severed && done - severed_at >= post_sever) {
      reason = "severed";
      break;
    }
  }
  if (out) std::fclose(out);
  std::printf("CALIB_RUN steps %ld reason %s\n", (long)done, reason.c_str());
  std::fflush(stdout);
}

void calib_bond(LAMMPS *lmp, const std::vector<std::string> &w) {
  if (w.size() < 2) die("calib_bond needs a sub-command");
  if (w[1] == "create") bond_create(lmp, w);
  else if (w[1] == "breaks") {
    if (w.size() != 3) die("calib_bond breaks FILE");
    g.breaks = open_out(w[2], "step,time,id1,id2,mode,x,y,z,sigma,tau,fn,fs");
  } else if (w[1] == "dump") {
    if (w.size() != 5 || w[3] != "every") die("calib_bond dump FILE every N");
    g.dump = open_out(w[2], "step,id1,id2,dist,fn,fs,mt,mb,area");
    g.dump_every = (int)num(w, 4, "every");
  } else if (w[1] == "list") {
    if (w.size() != 3) die("calib_bond list FILE");
    FILE *f = open_out(w[2], "id1,id2,d0,area,cross");
    const Bonds &b = g.b;
    for (size_t k = 0; k < b.size(); ++k)
      std::fprintf(f, "%d,%d,%.12g,%.12g,%d\n", b.t1[k], b.t2[k], b.d0[k], b.A[k], (int)b.cross[k]);
    std::fclose(f);
  } else if (w[1] == "timer") {  // calib_bond timer reset: restart the bond-time account (benchmarks)
    if (w.size() != 3 || w[2] != "reset") die("calib_bond timer reset");
    g.seconds = 0;
    g.bond_steps = 0;
    g.contact_links = 0;
  } else if (w[1] == "check_own") {  // calib_bond check_own: check the kept own sums every step (tests)
    if (w.size() != 2) die("calib_bond check_own");
    g.check_on = true;
  } else die("calib_bond: unknown sub-command " + w[1]);
}

}  // namespace

int main(int argc, char **argv) {
  std::string deck;
  std::vector<char *> largs{argv[0]};
  for (int k = 1; k < argc; ++k) {
    if (std::strcmp(argv[k], "-in") == 0 && k + 1 < argc) deck = argv[++k];
    else largs.push_back(argv[k]);
  }
  if (deck.empty()) {
    std::fprintf(stderr, "usage: calib-lmp -in DECK [liggghts options]\n");
    return 2;
  }
  std::ifstream in(deck);
  if (!in) {
    std::fprintf(stdout, "ERROR: cannot read deck %s\n", deck.c_str());
    return 1;
  }
  MPI_Init(&argc, &argv);
  LAMMPS *lmp = new LAMMPS((int)largs.size(), largs.data(), MPI_COMM_WORLD);
  std::string line, cmd;
  while (std::getline(in, line)) {
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.erase(hash);
    while (!line.empty() && std::isspace((unsigned char)line.back())) line.pop_back();
    if (!line.empty() && line.back() == '&') {
      line.pop_back();
      cmd += line + " ";
      continue;
    }
    cmd += line;
    std::vector<std::string> w = split(cmd);
    if (w.empty()) { cmd.clear(); continue; }
    if (w[0] == "calib_bond") calib_bond(lmp, w);
    else if (w[0] == "calib_run") calib_run(lmp, w);
    else lmp->input->one(cmd.c_str());
    cmd.clear();
  }
  if (g.breaks) std::fclose(g.breaks);
  if (g.dump) std::fclose(g.dump);
  if (g.check_on) std::printf("CALIB_OWN_CHECK steps %ld max_rel %.3g\n", g.own_checked, g.own_check);
  std::printf("CALIB_BOND_TIME seconds %.6f bond_steps %.0f contact_links %.0f\n", g.seconds, g.bond_steps,
              g.contact_links);
  std::fflush(stdout);
  delete lmp;
  MPI_Finalize();
  return 0;
}
