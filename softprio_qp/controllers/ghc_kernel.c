/* softprio_qp: the GHC's S and c in one pass (controllers/ghc_kernel.py writes the constants
 * above this body and hands it to CasADi as the body of a generated function).
 *
 * In:  rows  (NV x NR, column-major: column r is one row of a task that does not span the space)
 *      b     (NB: every task's right-hand side, task after task)
 *      alpha (NT x NT, column-major: alpha[i + NT j] is the priority of task j over task i)
 * Out: S (NV x NV) = (sum_i P_i H_i^-1 P_i^T + ridge)^-1 and c (NV) = S (sum_i P_i H_i^-1 A_i^T b_i),
 *      what the QP reads (the ridge: s_ridge times the mean eigenvalue, controllers/ghc.py).
 *
 * P_i = al I - U^T D U (controllers/projectors.py): U the rows of the other tasks orthonormalised
 * in the order of task i's priorities (a real sort; ties by index), D their weights less a_F,
 * al = 1 - a_F. One Gram-Schmidt per distinct order, and orders that begin alike share the
 * vectors of their common beginning (and a row projected on those vectors once is not projected
 * on them again); an order stops once its basis spans the space. With U
 * orthonormal, P^2 = al^2 I - U^T (2 al D - D^2) U, and by Woodbury, with
 * K = (w I + A A^T)^-1 = L^-T L^-1 and F = P A^T L^-T:
 *   P H^-1 P = (P^2 - F F^T) / w,   P H^-1 A^T b = F L^-1 b        (a task of m rows)
 *   P H^-1 P = P^2 / (1 + w),       P H^-1 b = P b / (1 + w)        (a task with A = I)
 * so each task costs its own m rows, and the U^T E U parts are summed per shared vector. */
{
/* a dot product of NV numbers in four running sums (the adds of one sum wait on each other):
 * in pairs of SIMD lanes where the compiler has vector types (GCC, Clang), else in scalars */
#if defined(__GNUC__)
  typedef double softprio_pair __attribute__((vector_size(16)));
#define SOFTPRIO_DOT(out, x, y) do { \
    softprio_pair a_ = {0.0, 0.0}, b_ = {0.0, 0.0}, xa_, ya_, xb_, yb_; casadi_real s_; int k_; \
    for (k_ = 0; k_ + 3 < NV; k_ += 4) { \
      __builtin_memcpy(&xa_, (x) + k_, sizeof xa_); __builtin_memcpy(&ya_, (y) + k_, sizeof ya_); \
      __builtin_memcpy(&xb_, (x) + k_ + 2, sizeof xb_); __builtin_memcpy(&yb_, (y) + k_ + 2, sizeof yb_); \
      a_ += xa_ * ya_; b_ += xb_ * yb_; \
    } \
    a_ += b_; s_ = a_[0] + a_[1]; \
    for (; k_ < NV; ++k_) s_ += (x)[k_] * (y)[k_]; \
    (out) = s_; \
  } while (0)
#else
#define SOFTPRIO_DOT(out, x, y) do { \
    casadi_real s0_ = 0.0, s1_ = 0.0, s2_ = 0.0, s3_ = 0.0; int k_; \
    for (k_ = 0; k_ + 3 < NV; k_ += 4) { \
      s0_ += (x)[k_] * (y)[k_]; s1_ += (x)[k_ + 1] * (y)[k_ + 1]; \
      s2_ += (x)[k_ + 2] * (y)[k_ + 2]; s3_ += (x)[k_ + 3] * (y)[k_ + 3]; \
    } \
    s0_ = (s0_ + s2_) + (s1_ + s3_); \
    for (; k_ < NV; ++k_) s0_ += (x)[k_] * (y)[k_]; \
    (out) = s0_; \
  } while (0)
#endif
  casadi_real pool[NPOOL][NV]; /* basis vectors, shared by the orders that begin alike */
  casadi_real pool_weight[NPOOL]; /* each vector's summed coefficient in S */
  int pool_owner[NPOOL];
  int base_vectors[NT][NV], base_rank[NT], base_used[NT], base_order[NT][NM];
  int base_count[NT][NM + 1]; /* vectors after the first t tasks of the order */
  /* a row's point after each task boundary t of the first basis that projected it (rc_base[r],
   * its first base_count[rc_base][t] vectors, t < rc_upto[r]): a later basis that begins with
   * the same vectors starts there (the same arithmetic, not repeated) */
  casadi_real rcache[NR][NM][NV];
  int rc_base[NR], rc_upto[NR];
  casadi_real lower[NV * NV], diag = 0.0, cc[NV], dominance[NT];
  int n_bases = 0, n_pool = 0, i, j, k, r, t, ii, proc[NT];
  for (k = 0; k < NV * NV; ++k) lower[k] = 0.0;
  for (k = 0; k < NV; ++k) cc[k] = 0.0;
  for (k = 0; k < NR; ++k) rc_base[k] = -1;
  /* the tasks from the most dominant down (any order gives the same sums; this one lets each
   * basis begin as the one before it did, as a ranking's orders do) */
  for (i = 0; i < NT; ++i) {
    dominance[i] = 0.0;
    for (j = 0; j < NT; ++j) if (j != i) dominance[i] += alpha[j + NT * i];
    for (k = i; k > 0 && dominance[proc[k - 1]] < dominance[i]; --k) proc[k] = proc[k - 1];
    proc[k] = i;
  }
  for (ii = 0; ii < NT; ++ii) {
    const casadi_real *weights_row; /* alpha[i + NT j] = weights_row[NT j] */
    casadi_real a_full = 0.0, al, scale, d[NV];
    int order[NM], n = 0, g = -1, *vec, rank;
    i = proc[ii];
    weights_row = alpha + i;
    for (j = 0; j < NT; ++j) {
      if (first_row[j] < 0) {
        if (weights_row[NT * j] > a_full) a_full = weights_row[NT * j];
        continue;
      }
      /* insertion by decreasing weight, ties by index (the numeric form's sort) */
      for (k = n; k > 0 && weights_row[NT * order[k - 1]] < weights_row[NT * j]; --k) order[k] = order[k - 1];
      order[k] = j;
      ++n;
    }
    /* a stored basis whose order begins as this one up to where it stopped */
    for (k = 0; k < n_bases && g < 0; ++k) {
      for (t = 0; t < base_used[k] && base_order[k][t] == order[t]; ++t) {}
      if (t == base_used[k]) g = k;
    }
    if (g < 0) { /* a new basis: the longest common beginning, then Gram-Schmidt */
      int best = 0, from = -1, count = 0;
      for (k = 0; k < n_bases; ++k) {
        for (t = 0; t < base_used[k] && base_order[k][t] == order[t]; ++t) {}
        if (t > best) { best = t; from = k; }
      }
      g = n_bases++;
      if (from >= 0) count = base_count[from][best];
      for (k = 0; k < count; ++k) base_vectors[g][k] = base_vectors[from][k];
      for (t = 0; t <= best; ++t) base_count[g][t] = from >= 0 ? base_count[from][t] : 0;
      for (t = 0; t < n; ++t) base_order[g][t] = order[t];
      rank = count;
      for (t = best; t < n && rank < NV; ++t) {
        const int task = order[t];
        for (r = 0; r < heights[task] && rank < NV; ++r) {
          const int col = first_row[task] + r, src = rc_base[col];
          const casadi_real *row = rows + NV * col, *start = row;
          casadi_real v[NV], norm = 0.0, residual = 0.0; /* apart from the pool: held in registers */
          int j0 = 0, next = t + 1; /* next: the boundary whose point to keep next (none: t + 1) */
          if (src >= 0 && best > 0 && best < rc_upto[col] && base_count[src][best] == count) {
            for (j = 0; j < count && base_vectors[src][j] == base_vectors[g][j]; ++j) {}
            if (j == count) { j0 = count; start = rcache[col][best]; }
          } else if (src < 0 && count == 0) { /* from the start: keep its point at each boundary */
            rc_base[col] = g;
            rc_upto[col] = t + 1;
            next = 1;
          }
          for (k = 0; k < NV; ++k) v[k] = start[k];
          SOFTPRIO_DOT(norm, row, row);
          for (j = j0; j < rank; ++j) {
            const casadi_real *u = pool[base_vectors[g][j]];
            casadi_real s;
            for (; next <= t && base_count[g][next] == j; ++next) { /* boundary `next` begins at j */
              int m;
              for (m = 0; m < NV; ++m) rcache[col][next][m] = v[m];
            }
            SOFTPRIO_DOT(s, u, v);
            for (k = 0; k < NV; ++k) v[k] -= s * u[k];
          }
          for (; next <= t; ++next) { /* the boundaries at the current rank */
            int m;
            for (m = 0; m < NV; ++m) rcache[col][next][m] = v[m];
          }
          SOFTPRIO_DOT(residual, v, v);
          norm = sqrt(norm);
          residual = sqrt(residual);
          if (norm > 0.0 && residual > rank_tol * norm) {
            for (k = 0; k < NV; ++k) pool[n_pool][k] = v[k] / residual;
            pool_owner[n_pool] = task;
            pool_weight[n_pool] = 0.0;
            base_vectors[g][rank++] = n_pool++;
          }
        }
        base_count[g][t + 1] = rank;
      }
      base_rank[g] = rank;
      base_used[g] = t;
    }
    vec = base_vectors[g];
    rank = base_rank[g];
    al = 1.0 - a_full;
    scale = first_row[i] < 0 ? 1.0 / (1.0 + ghc_w) : 1.0 / ghc_w;
    diag += al * al * scale;
    for (k = 0; k < rank; ++k) {
      casadi_real dk = weights_row[NT * pool_owner[vec[k]]] - a_full;
      d[k] = dk > 0.0 ? dk : 0.0;
      pool_weight[vec[k]] += (2.0 * al * d[k] - d[k] * d[k]) * scale;
    }
    if (first_row[i] < 0) { /* A = I: c += P b / (1 + w) */
      const casadi_real *bi = b + b_first[i];
      for (k = 0; k < NV; ++k) cc[k] += al * scale * bi[k];
      for (j = 0; j < rank; ++j) {
        const casadi_real *u = pool[vec[j]];
        casadi_real s;
        SOFTPRIO_DOT(s, u, bi);
        s *= d[j] * scale;
        for (k = 0; k < NV; ++k) cc[k] -= s * u[k];
      }
    } else { /* m rows: F = P A^T L^-T, S -= F F^T / w, c += F L^-1 b */
      const int m = heights[i];
      const casadi_real *a = rows + NV * first_row[i], *bi = b + b_first[i];
      casadi_real f[MAXH][NV], chol[MAXH][MAXH], y[MAXH];
      for (r = 0; r < m; ++r) {
        const casadi_real *ar = a + NV * r;
        for (k = 0; k < NV; ++k) f[r][k] = al * ar[k];
        for (j = 0; j < rank; ++j) {
          const casadi_real *u = pool[vec[j]];
          casadi_real s;
          if (d[j] == 0.0) continue;
          SOFTPRIO_DOT(s, u, ar);
          s *= d[j];
          for (k = 0; k < NV; ++k) f[r][k] -= s * u[k];
        }
        for (t = 0; t <= r; ++t) { /* chol = lower Cholesky factor of w I + A A^T */
          const casadi_real *at = a + NV * t;
          casadi_real s;
          SOFTPRIO_DOT(s, ar, at);
          s += r == t ? ghc_w : 0.0;
          for (k = 0; k < t; ++k) s -= chol[r][k] * chol[t][k];
          chol[r][t] = r == t ? sqrt(s) : s / chol[t][t];
        }
      }
      for (r = 0; r < m; ++r) { /* f <- f L^-T (row r of F from the rows before), y = L^-1 b */
        casadi_real s = bi[r];
        for (t = 0; t < r; ++t) {
          for (k = 0; k < NV; ++k) f[r][k] -= chol[r][t] * f[t][k];
          s -= chol[r][t] * y[t];
        }
        for (k = 0; k < NV; ++k) f[r][k] /= chol[r][r];
        y[r] = s / chol[r][r];
        for (k = 0; k < NV; ++k) cc[k] += y[r] * f[r][k];
        for (j = 0; j < NV; ++j) {
          const casadi_real fj = f[r][j] * scale;
          for (k = 0; k <= j; ++k) lower[NV * j + k] -= fj * f[r][k];
        }
      }
    }
  }
  for (t = 0; t < n_pool; ++t) { /* the U^T E U parts, once per shared vector */
    const casadi_real *u = pool[t], e = pool_weight[t];
    if (e == 0.0) continue;
    for (j = 0; j < NV; ++j) {
      const casadi_real ej = e * u[j];
      for (k = 0; k <= j; ++k) lower[NV * j + k] -= ej * u[k];
    }
  }
  { /* S + ridge = L L^T (lower, in place), S^-1 = L^-T L^-1, and S^-1 c; a matrix that is not
     * positive definite gives NaN (the QP then fails, as the CasADi form's would) */
    casadi_real trace = 0.0, ridge;
    for (j = 0; j < NV; ++j) trace += lower[NV * j + j] + diag;
    ridge = s_ridge * trace / NV;
    for (j = 0; j < NV; ++j) {
      for (k = 0; k <= j; ++k) {
        casadi_real x = lower[NV * j + k] + (j == k ? diag + ridge : 0.0);
        for (t = 0; t < k; ++t) x -= lower[NV * j + t] * lower[NV * k + t];
        lower[NV * j + k] = j == k ? sqrt(x) : x / lower[NV * k + k];
      }
    }
    for (j = 0; j < NV; ++j) { /* column j of L^-1 (lower: rows j..), in S's column j for now */
      for (k = 0; k < NV; ++k) {
        casadi_real x = k == j ? 1.0 : 0.0;
        if (k < j) { S[NV * j + k] = 0.0; continue; }
        for (t = j; t < k; ++t) x -= lower[NV * k + t] * S[NV * j + t];
        S[NV * j + k] = x / lower[NV * k + k];
      }
    }
    for (j = 0; j < NV; ++j) { /* (L^-T L^-1)_jk = sum_t (L^-1)_tj (L^-1)_tk, t >= max(j, k) */
      for (k = 0; k <= j; ++k) {
        casadi_real x = 0.0;
        for (t = j; t < NV; ++t) x += S[NV * j + t] * S[NV * k + t];
        lower[NV * j + k] = x;
      }
    }
    for (j = 0; j < NV; ++j) {
      for (k = 0; k < j; ++k) S[NV * j + k] = S[NV * k + j] = lower[NV * j + k];
      S[NV * j + j] = lower[NV * j + j];
    }
    for (j = 0; j < NV; ++j) {
      casadi_real x;
      SOFTPRIO_DOT(x, S + NV * j, cc);
      c[j] = x;
    }
  }
#undef SOFTPRIO_DOT
}
