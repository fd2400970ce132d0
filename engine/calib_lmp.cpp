// calib-lmp: LIGGGHTS 3.8 driver with calib's parallel-bond model.
//
// The stock Debian LIGGGHTS has no breakable bond.  This program links libliggghts, reads a deck line by line and
// passes every line to the engine, except calib's own commands:
//
//   calib_bond create FIXID gap G rmul L kn KN ks KS ten T coh C [betan B] [betas B] [cut_x X]
//       Form bonds once between every pair whose surface gap is <= G (m) and install the bond force callback on the
//       `fix FIXID all external pf/callback 1 1` defined earlier in the deck.  Bonds crossing the plane x = X are
//       counted separately (the cut plane).
//   calib_bond breaks FILE          every break: step,time,id1,id2,mode,x,y,z,sigma,tau,fn,fs
//   calib_bond dump FILE every N    intact bond state every N steps (tests)
//   calib_bond list FILE            the bonds as formed: id1,id2,d0,area,cross
//   calib_run NSTEPS every N series FILE [force FIXID] [stop_frac F]
//       run NSTEPS in chunks of N, writing step,time,natoms,intact,intact_cross,fx,fy,fz per chunk; stop early when
//       every bond crossing the cut plane is broken and |fz| fell below F x peak (the straw is severed).
//
// Parallel bond (Potyondy & Cundall 2004, PFC 5 linear parallel bond): bond radius Rb = rmul*min(R1,R2),
// A = pi Rb^2, I = pi Rb^4/4, J = pi Rb^4/2.  Normal force Fn = kn A (d - d0) (tension > 0, exact form of the
// incremental update); shear force, twisting and bending moments are incremental:
//   dFs = -ks A dUs,   dMt = -ks J dTheta_t,   dMb = -kn I dTheta_b,
// rotated with the contact plane each step.  Breaks when sigma = Fn/A + |Mb| Rb/I >= ten (tension/bending) or
// tau = |Fs|/A + |Mt| Rb/J >= coh (shear/twist).  Optional viscous bond damping with critical ratios betan, betas:
// c = 2 beta sqrt(m_eff k) on the relative normal/shear velocity (not counted in the strength check).
// Serial only (boundary f f f, one process): forces on ghost atoms are not reverse-communicated by fix external.

#include "lammps.h"
#include "atom.h"
#include "comm.h"
#include "fix.h"
#include "fix_external.h"
#include "input.h"
#include "modify.h"
#include "update.h"
#include "library.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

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
inline void add(double *p, Vec a) { p[0] += a.x; p[1] += a.y; p[2] += a.z; }

struct Bond {
  int t1, t2;         // atom tags
  double d0;          // reference centre distance (m)
  double rb, A, I, J; // bond radius, area, second moments
  double knA, ksA, knI, ksJ;
  double cn, cs;      // dashpot coefficients (N s/m)
  Vec fs;             // shear force on atom 2 (N)
  double mt;          // twisting moment on atom 2 about n (N m)
  Vec mb;             // bending moment on atom 2 (N m)
  bool cross;         // crosses the cut plane
  bool intact;
};

struct Model {
  LAMMPS *lmp = nullptr;
  std::vector<Bond> bonds;
  double ten = 0, coh = 0;
  bigint last_step = -1;
  long intact = 0, intact_cross = 0, total_cross = 0;
  FILE *breaks = nullptr;
  FILE *dump = nullptr;
  int dump_every = 0;
  double seconds = 0;     // wall time inside the bond callback
  double bond_steps = 0;  // number of bond updates done
};

Model g;

void die(const std::string &msg) {
  std::fprintf(stdout, "ERROR: %s\n", msg.c_str());
  std::fflush(stdout);
  std::exit(1);
}

// Break check and force assembly for one bond.  advance=false re-applies the state (setup call, same step).
void bond_callback(void *, bigint step, int nlocal, int *, double **x, double **fext) {
  auto t0 = std::chrono::steady_clock::now();
  Atom *atom = g.lmp->atom;
  double **v = atom->v, **omega = atom->omega, **torque = atom->torque;
  double *radius = atom->radius;
  const double dt = g.lmp->update->dt;
  const bool advance = step != g.last_step;
  g.last_step = step;
  for (int i = 0; i < nlocal; ++i) fext[i][0] = fext[i][1] = fext[i][2] = 0.0;
  const double time = g.lmp->update->atime + (step - g.lmp->update->atimestep) * dt;

  for (Bond &b : g.bonds) {
    if (!b.intact) continue;
    const int i = atom->map(b.t1), j = atom->map(b.t2);
    if (i < 0 || j < 0 || i >= nlocal || j >= nlocal) {  // an atom was lost: the bond goes with it
      b.intact = false;
      --g.intact;
      if (b.cross) --g.intact_cross;
      if (g.breaks) std::fprintf(g.breaks, "%ld,%.9g,%d,%d,lost,nan,nan,nan,nan,nan,nan,nan\n", (long)step, time, b.t1, b.t2);
      continue;
    }
    const Vec xi = load(x[i]), xj = load(x[j]);
    Vec d = xj - xi;
    const double dist = norm(d);
    const Vec n = (1.0 / dist) * d;
    const double ri = radius[i], rj = radius[j];
    const double half_gap = 0.5 * (dist - ri - rj);
    const Vec rci = (ri + half_gap) * n;         // centre i -> contact point
    const Vec rcj = (-(rj + half_gap)) * n;      // centre j -> contact point
    const Vec wi = load(omega[i]), wj = load(omega[j]);
    const Vec vc = (load(v[j]) + cross(wj, rcj)) - (load(v[i]) + cross(wi, rci));
    const double vn = dot(vc, n);
    const Vec vt = vc - vn * n;

    if (advance) {
      // rotate the stored shear force and bending moment into the new contact plane, keeping their magnitude
      double m0 = norm(b.fs);
      Vec fs = b.fs - dot(b.fs, n) * n;
      double m1 = norm(fs);
      b.fs = (m1 > 0) ? (m0 / m1) * fs : fs;
      m0 = norm(b.mb);
      Vec mb = b.mb - dot(b.mb, n) * n;
      m1 = norm(mb);
      b.mb = (m1 > 0) ? (m0 / m1) * mb : mb;
      // increments from the relative motion during dt
      b.fs = b.fs - (b.ksA * dt) * vt;
      const Vec wr = wj - wi;
      const double wn = dot(wr, n);
      b.mt -= b.ksJ * wn * dt;
      b.mb = b.mb - (b.knI * dt) * (wr - wn * n);
    }
    const double fn = b.knA * (dist - b.d0);  // tension positive
    const double fs_mag = norm(b.fs), mb_mag = norm(b.mb);
    const double sigma = fn / b.A + mb_mag * b.rb / b.I;
    const double tau = fs_mag / b.A + std::fabs(b.mt) * b.rb / b.J;
    if (advance && (sigma >= g.ten || tau >= g.coh)) {
      b.intact = false;
      --g.intact;
      if (b.cross) --g.intact_cross;
      if (g.breaks) {
        const Vec c = xi + rci;
        const char *mode = (sigma / g.ten >= tau / g.coh) ? "tension" : "shear";
        std::fprintf(g.breaks, "%ld,%.9g,%d,%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n", (long)step, time, b.t1,
                     b.t2, mode, c.x, c.y, c.z, sigma, tau, fn, fs_mag);
      }
      continue;
    }
    // force on j: spring (tension pulls j toward i) + shear + dashpots; i gets the opposite
    const Vec fj = (-fn - b.cn * vn) * n + b.fs - b.cs * vt;
    add(fext[j], fj);
    add(fext[i], -1.0 * fj);
    const Vec m = b.mt * n + b.mb;
    add(torque[j], cross(rcj, fj) + m);
    add(torque[i], cross(rci, -1.0 * fj) - 1.0 * m);
  }
  if (advance) g.bond_steps += g.intact;

  if (g.dump && advance && g.dump_every > 0 && step % g.dump_every == 0) {
    for (const Bond &b : g.bonds) {
      if (!b.intact) continue;
      const int i = atom->map(b.t1), j = atom->map(b.t2);
      const double dist = norm(load(x[j]) - load(x[i]));
      const double fn = b.knA * (dist - b.d0);
      std::fprintf(g.dump, "%ld,%d,%d,%.12g,%.12g,%.12g,%.12g,%.12g,%.12g\n", (long)step, b.t1, b.t2, dist, fn,
                   norm(b.fs), b.mt, norm(b.mb), b.A);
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
  if (lmp->comm->nprocs != 1) die("calib_bond runs on one process only (run one serial engine per core)");
  const int ifix = lmp->modify->find_fix(w[2].c_str());
  if (ifix < 0) die("calib_bond create: no fix with ID " + w[2]);
  FixExternal *fe = dynamic_cast<FixExternal *>(lmp->modify->fix[ifix]);
  if (!fe) die("calib_bond create: fix " + w[2] + " is not a fix external");
  double gap = 0, rmul = 0.5, kn = -1, ks = -1, ten = -1, coh = -1, betan = 0, betas = 0, cut_x = NAN;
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
    else die("calib_bond create: unknown keyword " + key);
  }
  if (kn <= 0 || ks <= 0 || ten <= 0 || coh <= 0 || rmul <= 0 || gap < 0)
    die("calib_bond create: kn, ks, ten, coh, rmul must be > 0 and gap >= 0");
  g.lmp = lmp;
  g.ten = ten;
  g.coh = coh;
  Atom *atom = lmp->atom;
  const int nlocal = atom->nlocal;
  double **x = atom->x;
  std::vector<int> order(nlocal);
  for (int i = 0; i < nlocal; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](int a, int b) { return x[a][0] < x[b][0]; });
  double rmax = 0;
  for (int i = 0; i < nlocal; ++i) rmax = std::max(rmax, atom->radius[i]);
  const double reach = 2 * rmax + gap;
  for (int a = 0; a < nlocal; ++a) {
    const int i = order[a];
    for (int bidx = a + 1; bidx < nlocal; ++bidx) {
      const int j = order[bidx];
      if (x[j][0] - x[i][0] > reach) break;
      const Vec d = load(x[j]) - load(x[i]);
      const double dist = norm(d);
      const double ri = atom->radius[i], rj = atom->radius[j];
      if (dist - ri - rj > gap) continue;
      Bond b{};
      b.t1 = atom->tag[i];
      b.t2 = atom->tag[j];
      b.d0 = dist;
      b.rb = rmul * std::min(ri, rj);
      b.A = M_PI * b.rb * b.rb;
      b.I = 0.25 * M_PI * std::pow(b.rb, 4);
      b.J = 2 * b.I;
      b.knA = kn * b.A;
      b.ksA = ks * b.A;
      b.knI = kn * b.I;
      b.ksJ = ks * b.J;
      const double meff = atom->rmass[i] * atom->rmass[j] / (atom->rmass[i] + atom->rmass[j]);
      b.cn = 2 * betan * std::sqrt(meff * b.knA);
      b.cs = 2 * betas * std::sqrt(meff * b.ksA);
      b.fs = {0, 0, 0};
      b.mb = {0, 0, 0};
      b.mt = 0;
      b.cross = !std::isnan(cut_x) && (x[i][0] - cut_x) * (x[j][0] - cut_x) < 0;
      b.intact = true;
      g.bonds.push_back(b);
    }
  }
  g.intact = (long)g.bonds.size();
  g.intact_cross = 0;
  for (const Bond &b : g.bonds) g.intact_cross += b.cross;
  g.total_cross = g.intact_cross;
  fe->set_callback(bond_callback, nullptr);
  std::printf("CALIB_BONDS total %ld cross %ld\n", g.intact, g.intact_cross);
  std::fflush(stdout);
}

FILE *open_out(const std::string &path, const char *header) {
  FILE *f = std::fopen(path.c_str(), "w");
  if (!f) die("cannot write " + path);
  std::fprintf(f, "%s\n", header);
  return f;
}

void calib_run(LAMMPS *lmp, const std::vector<std::string> &w) {
  const bigint nsteps = (bigint)num(w, 1, "calib_run NSTEPS");
  bigint every = 1000;
  std::string series, force_fix;
  double stop_frac = -1;
  for (size_t k = 2; k < w.size(); k += 2) {
    if (k + 1 >= w.size()) die("calib_run: missing value for " + w[k]);
    if (w[k] == "every") every = (bigint)num(w, k + 1, "every");
    else if (w[k] == "series") series = w[k + 1];
    else if (w[k] == "force") force_fix = w[k + 1];
    else if (w[k] == "stop_frac") stop_frac = num(w, k + 1, "stop_frac");
    else die("calib_run: unknown keyword " + w[k]);
  }
  if (every <= 0 || nsteps < 0) die("calib_run: NSTEPS >= 0 and every > 0 required");
  Fix *ff = nullptr;
  if (!force_fix.empty()) {
    const int ifix = lmp->modify->find_fix(force_fix.c_str());
    if (ifix < 0) die("calib_run: no fix with ID " + force_fix);
    ff = lmp->modify->fix[ifix];
  }
  FILE *out = series.empty() ? nullptr : open_out(series, "step,time,natoms,intact,intact_cross,fx,fy,fz");
  double peak = 0;
  bigint done = 0;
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
    if (out) {
      std::fprintf(out, "%ld,%.9g,%ld,%ld,%ld,%.9g,%.9g,%.9g\n", (long)lmp->update->ntimestep, time,
                   (long)lmp->atom->natoms, g.intact, g.intact_cross, f[0], f[1], f[2]);
      std::fflush(out);
    }
    if (g.breaks) std::fflush(g.breaks);
    if (!std::isfinite(f[0] + f[1] + f[2])) { reason = "nan"; break; }
    peak = std::max(peak, std::fabs(f[2]));
    if (stop_frac > 0 && g.total_cross > 0 && g.intact_cross == 0 && peak > 0 && std::fabs(f[2]) < stop_frac * peak) {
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
    for (const Bond &b : g.bonds) std::fprintf(f, "%d,%d,%.12g,%.12g,%d\n", b.t1, b.t2, b.d0, b.A, (int)b.cross);
    std::fclose(f);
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
  std::printf("CALIB_BOND_TIME seconds %.6f bond_steps %.0f\n", g.seconds, g.bond_steps);
  std::fflush(stdout);
  delete lmp;
  MPI_Finalize();
  return 0;
}
