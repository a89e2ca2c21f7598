/* ---- nmpnn-design stepper loop (${pair}, ${n_stage} stages); see nmpnn_design/closed_loop/stepper.py ---- */
#define NX ${n_x}
#define NT ${n_taps}
#define NYT ${n_y_taps}
#define NREC ${n_rec}
#define NRS ${n_rec_state}
#define NSIG ${n_signals}
#define NCHUNK ${chunk}
#define NSTAGE ${n_stage}
#define TD ${Td}
#define EXPO ${exponent}
${sparsities}

typedef struct {
  const casadi_real** arg; casadi_real** res; casadi_int* iw; casadi_real* w;
  const casadi_real* taps; const casadi_real* law; casadi_real bound; long n_rhs;
} nmpnn_ctx;

/* a state component beyond the bound (or NaN) is frozen inside the interval: a finite-time escape then
   ends as "diverged" at the next sample (the Simulator's guard, docs/simulation.md) */
static void nmpnn_guard(const nmpnn_ctx* m, const casadi_real* X, casadi_real* Xdot) {
  int i;
  for (i = 0; i < NX; ++i) if (!(fabs(X[i]) <= m->bound)) Xdot[i] = 0;
}

static int nmpnn_f(nmpnn_ctx* m, const casadi_real* X, casadi_real* Xdot, casadi_real* u) {
  int flag;
  m->arg[0] = X; m->arg[1] = m->taps; m->arg[2] = m->law;
  m->res[0] = Xdot; m->res[1] = u;
  m->n_rhs++;
  flag = nmpnn_rhs(m->arg, m->res, m->iw, m->w, 0);
  nmpnn_guard(m, X, Xdot);
  return flag;
}

static int nmpnn_finite(const casadi_real* v, int n) {
  int i;
  for (i = 0; i < n; ++i) if (!(v[i] - v[i] == 0)) return 0;
  return 1;
}

static int nmpnn_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  casadi_int a1, r1, i1, w1, a2, r2, i2, w2;
  nmpnn_rhs_work(&a1, &r1, &i1, &w1);
  nmpnn_record_work(&a2, &r2, &i2, &w2);
  if (sz_arg) *sz_arg = ${n_in} + (a1 > a2 ? a1 : a2) + 4;
  if (sz_res) *sz_res = ${n_out} + (r1 > r2 ? r1 : r2) + 4;
  if (sz_iw) *sz_iw = (i1 > i2 ? i1 : i2);
  if (sz_w) *sz_w = ${n_work} + (w1 > w2 ? w1 : w2);
  return 0;
}
${api}

static int nmpnn_chunk(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int nrec) {
  const casadi_real *S0 = arg[0], *law = arg[2], *set = arg[3];
  const casadi_real rtol = set[0], atol = set[1], bound = set[2];
  const long max_steps = (long)set[3];
  const int n_active = (int)set[4], want_signals = nrec == NREC;
  casadi_real *k = w, *X = k + NSTAGE * NX, *Xs = X + NX, *X0 = Xs + NX;
  casadi_real *taps = X0 + NX, *cw = taps + NT;
  casadi_real *rec = res[2], h = arg[1] ? arg[1][0] : 0;
  nmpnn_ctx m = {arg + ${n_in}, res + ${n_out}, iw, cw, taps, law, bound, 0};
  long accepted = 0, rejected = 0;
  int status = 0, done = 0, j, i;
  for (i = 0; i < NX; ++i) X[i] = S0[i];
  for (i = 0; i < NT; ++i) taps[i] = S0[NX + i];
  if (!(h > 0) || h > TD) h = TD;
  for (j = 0; j < NCHUNK && status < 2; ++j) {
    casadi_real *col = rec ? rec + j * nrec : 0;
    casadi_real smax = 0, u_k = 0, u_end = 0, t = 0;
    long steps = 0;
    int last = 0, rejected_here = 0;
    if (col) { for (i = 0; i < nrec; ++i) col[i] = NAN; for (i = 0; i < NRS; ++i) col[i] = X[i]; }
    if (j >= n_active) continue;                      /* inactive column: the state only */
    for (i = 0; i < NX; ++i) { casadi_real a = fabs(X[i]); if (!(a <= smax) && smax == smax) smax = a; }
    for (i = 0; i < NT; ++i) { casadi_real a = fabs(taps[i]); if (!(a <= smax) && smax == smax) smax = a; }
    if (col) col[NRS + 2] = smax;
    if (status == 1 || !(smax <= bound)) { status = 1; continue; }   /* frozen */
    for (i = 0; i < NX; ++i) X0[i] = X[i];
    if (col && want_signals) {                         /* the record at t_k^+ comes first, */
      m.arg[0] = X; m.arg[1] = taps; m.arg[2] = law;   /* with the first stage in the same call */
      m.res[0] = col + NRS + 3; m.res[1] = col + NRS + 1; m.res[2] = k; m.res[3] = &u_k;
      m.n_rhs++;
      if (nmpnn_record(m.arg, m.res, m.iw, m.w, 0)) { status = 2; break; }
      nmpnn_guard(&m, X, k);
      col[NRS + 1] = fabs(col[NRS + 1]);
    } else if (nmpnn_f(&m, X, k, &u_k)) { status = 2; break; }
    if (col) col[NRS] = u_k;
    if (!nmpnn_finite(k, NX) || !(u_k - u_k == 0)) { status = 2; break; }
    while (!last) {                                    /* [t_k, t_k+1] by steps of size control */
      casadi_real hh = h, err = 0, fac;
      if (steps >= max_steps) { status = 4; break; }
      if (h < 1e-12 * TD) { status = 3; break; }
      if (t + h >= TD * (1 - 1e-12)) { hh = TD - t; last = 1; }
${stages}
      if (err == 0) {
        for (i = 0; i < NX; ++i) {
          casadi_real ax = fabs(X[i]), an = fabs(Xs[i]);
          casadi_real e = fabs(hh * (${error})) / (atol + rtol * (ax > an ? ax : an));
          if (!(e <= err) && err == err) err = e;         /* a NaN stays (the step is rejected) */
        }
      }
      ++steps;
      if (err <= 1) {
        fac = err > 0 ? 0.9 * pow(err, -EXPO) : 5.0;
        fac = fac > 5.0 ? 5.0 : (fac < 0.2 ? 0.2 : fac);
        if (rejected_here && fac > 1) fac = 1;
        for (i = 0; i < NX; ++i) { X[i] = Xs[i]; k[i] = k[(NSTAGE - 1) * NX + i]; }   /* FSAL */
        t += hh; ++accepted; rejected_here = 0;
        if (!last || hh * fac > h) h = hh * fac;       /* a landing step keeps the unclipped h */
      } else {
        fac = (err == err && err < INFINITY) ? 0.9 * pow(err, -EXPO) : 0.2;
        h = hh * (fac < 0.2 ? 0.2 : (fac > 0.9 ? 0.9 : fac));
        last = 0; ++rejected; rejected_here = 1;
      }
    }
    if (status >= 2) { for (i = 0; i < NX; ++i) X[i] = X0[i]; break; }
    /* tap shift: y taps <- y(t_k), u taps <- u(t_(k+1)^-), the controller's u at the landing point */
    for (i = NYT - 1; i > 0; --i) taps[i] = taps[i - 1];
    if (NYT > 0) taps[0] = X0[0];
    for (i = NT - 1; i > NYT; --i) taps[i] = taps[i - 1];
    taps[NYT] = u_end;
    ++done;
  }
  if (res[0]) { for (i = 0; i < NX; ++i) res[0][i] = X[i]; for (i = 0; i < NT; ++i) res[0][NX + i] = taps[i]; }
  if (res[1]) res[1][0] = h;
  if (res[3]) { res[3][0] = done; res[3][1] = status; res[3][2] = accepted; res[3][3] = rejected;
                res[3][4] = (casadi_real)m.n_rhs; }
  return 0;
}

CASADI_SYMBOL_EXPORT int chunk(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  return nmpnn_chunk(arg, res, iw, w, NREC);
}
CASADI_SYMBOL_EXPORT int chunk_lean(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  return nmpnn_chunk(arg, res, iw, w, NRS + 3);
}
