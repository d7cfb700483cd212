/* softprio_qp: the GHC's S and c in one pass (controllers/ghc_kernel.py writes the constants
 * above this body and hands it to CasADi as the body of a generated function).
 *
 * In:  rows  (NV x NR, column-major: column r is one row of a task that does not span the space)
 *      b     (NB: every task's right-hand side, task after task)
 *      alpha (NT x NT, column-major: alpha[i + NT j] is the priority of task j over task i)
 * Out: S (NV x NV) = sum_i P_i H_i^-1 P_i^T,  c (NV) = sum_i P_i H_i^-1 A_i^T b_i.
 *
 * P_i = al I - U^T D U (controllers/projectors.py): U the rows of the other tasks orthonormalised
 * in the order of task i's priorities (a real sort; ties by index), D their weights less a_F,
 * al = 1 - a_F. One Gram-Schmidt per distinct order, and orders that begin alike share the
 * vectors of their common beginning; an order stops once its basis spans the space. With U
 * orthonormal, P^2 = al^2 I - U^T (2 al D - D^2) U, and by Woodbury, with
 * K = (w I + A A^T)^-1 = L^-T L^-1 and F = P A^T L^-T:
 *   P H^-1 P = (P^2 - F F^T) / w,   P H^-1 A^T b = F L^-1 b        (a task of m rows)
 *   P H^-1 P = P^2 / (1 + w),       P H^-1 b = P b / (1 + w)        (a task with A = I)
 * so each task costs its own m rows, and the U^T E U parts are summed per shared vector. */
{
  casadi_real pool[NPOOL][NV]; /* basis vectors, shared by the orders that begin alike */
  casadi_real pool_weight[NPOOL]; /* each vector's summed coefficient in S */
  int pool_owner[NPOOL];
  int base_vectors[NT][NV], base_rank[NT], base_used[NT], base_order[NT][NM];
  int base_count[NT][NM + 1]; /* vectors after the first t tasks of the order */
  casadi_real lower[NV * NV], diag = 0.0, cc[NV];
  int n_bases = 0, n_pool = 0, i, j, k, r, t;
  for (k = 0; k < NV * NV; ++k) lower[k] = 0.0;
  for (k = 0; k < NV; ++k) cc[k] = 0.0;
  for (i = 0; i < NT; ++i) {
    const casadi_real *weights_row = alpha + i; /* alpha[i + NT j] = weights_row[NT j] */
    casadi_real a_full = 0.0, al, scale, d[NV];
    int order[NM], n = 0, g = -1, *vec, rank;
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
          const casadi_real *row = rows + NV * (first_row[task] + r);
          casadi_real *v = pool[n_pool], norm = 0.0, residual = 0.0;
          for (k = 0; k < NV; ++k) { v[k] = row[k]; norm += row[k] * row[k]; }
          for (j = 0; j < rank; ++j) {
            const casadi_real *u = pool[base_vectors[g][j]];
            casadi_real s0 = 0.0, s1 = 0.0;
            for (k = 0; k + 1 < NV; k += 2) { s0 += u[k] * v[k]; s1 += u[k + 1] * v[k + 1]; }
            if (k < NV) s0 += u[k] * v[k];
            s0 += s1;
            for (k = 0; k < NV; ++k) v[k] -= s0 * u[k];
          }
          for (k = 0; k < NV; ++k) residual += v[k] * v[k];
          norm = sqrt(norm);
          residual = sqrt(residual);
          if (norm > 0.0 && residual > rank_tol * norm) {
            for (k = 0; k < NV; ++k) v[k] /= residual;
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
        casadi_real s = 0.0;
        for (k = 0; k < NV; ++k) s += u[k] * bi[k];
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
          casadi_real s = 0.0;
          if (d[j] == 0.0) continue;
          for (k = 0; k < NV; ++k) s += u[k] * ar[k];
          s *= d[j];
          for (k = 0; k < NV; ++k) f[r][k] -= s * u[k];
        }
        for (t = 0; t <= r; ++t) { /* chol = lower Cholesky factor of w I + A A^T */
          const casadi_real *at = a + NV * t;
          casadi_real s = r == t ? ghc_w : 0.0;
          for (k = 0; k < NV; ++k) s += ar[k] * at[k];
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
  for (j = 0; j < NV; ++j) {
    for (k = 0; k < j; ++k) S[NV * j + k] = S[NV * k + j] = lower[NV * j + k];
    S[NV * j + j] = lower[NV * j + j] + diag;
    c[j] = cc[j];
  }
}
