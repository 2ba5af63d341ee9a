/* The batch's time loop in C (agent/batch_kernel.py loads it with ctypes; agent/batch.py keeps the numpy loop).
 *
 * Each run is stepped through all its samples with the arithmetic of agent.batch's numpy loop: the compensated
 * sum of V Ts for the arc length, the curvature table's linear interpolation, the crosswind zone lookup, the
 * CAN delays as zero-started delay lines, [x_c+; u] = M [x_c; y_m] and x_p+ = [A_p, B_u, B_rho, B_w]
 * [x_p; u_a; rho; F].  Only the order of the additions inside the two products may differ from numpy's (a
 * controller row is summed over its non-zero entries in column order, a plant row over all of them), so a row
 * agrees with the numpy loop's to rounding.  Built without contraction (-ffp-contract=off): no fused
 * multiply-adds.  LANES runs are stepped side by side in GCC vectors (step_block has an AVX2 clone, chosen at
 * load time where the CPU has it); a run that leaves its divergence limit stops counting there, its lane zeroed.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LANES 4  /* one AVX2 register of doubles */
#define EDGE_ROWS 16  /* zone edges kept lane by lane for the crosswind lookup (more: read edge by edge) */

typedef double lanes_t __attribute__((vector_size(LANES * sizeof(double))));  /* one value of every lane */
typedef int64_t mask_t __attribute__((vector_size(LANES * sizeof(int64_t))));  /* a comparison: -1 (true) or 0 */

static inline int any(mask_t m) {
    int64_t r = 0;
    for (int l = 0; l < LANES; l++) r |= m[l];
    return r != 0;
}

static inline lanes_t where(mask_t m, lanes_t yes, lanes_t no) {
    return (lanes_t)(((mask_t)yes & m) | ((mask_t)no & ~m));
}

typedef struct {
    int64_t runs, n_p, width, n_z, ring, chunk_steps;
    const double *p_values;            /* (runs, n_p, width): every entry (the plant is nearly dense) */
    const int64_t *m_ptr, *m_cols;     /* controller entries by row */
    const double *m_values;            /* (realisations, entries) */
    const int64_t *m_of_run, *drive_of_run, *steps, *act, *sen;
    const double *limits;
    const double *roads;               /* (drives, 5): V Ts, lap (0: open), table start, table last, 1/spacing */
    const double *tables;
    const double *zones;               /* (drives, 3): zone lap (0: none), edge start, edge count */
    const double *edges, *forces;
    double *sum_y2, *max_y;
    int64_t *ended;
} batch_args;

static double wrapped(double s, double lap) {  /* np.mod(s, lap) for s >= 0; s itself without a lap */
    if (lap <= 0.0 || s < lap) return s;
    if (s < 2.0 * lap) return s - lap;
    return fmod(s, lap);
}

static double curvature(double x, const double *table, int64_t last, double inverse) {
    double pos = x * inverse;
    int64_t j = (int64_t)pos;  /* truncation, as int() */
    if (j < 0 || pos < 0.0) return table[0];
    if (j > last) return table[last + 1];
    double frac = pos - (double)j;
    return table[j] * (1.0 - frac) + table[j + 1] * frac;
}

/* out[r] = sum over row r's entries of values[e] * x[cols[e]] in every lane */
static inline __attribute__((always_inline)) void products(int64_t rows, const int64_t *ptr, const int64_t *cols,
                                                            const lanes_t *values, const lanes_t *x, lanes_t *out) {
    for (int64_t r = 0; r < rows; r++) {
        lanes_t acc = {0.0};
        for (int64_t e = ptr[r]; e < ptr[r + 1]; e++) acc += values[e] * x[cols[e]];
        out[r] = acc;
    }
}

/* out[r] = sum over c of values[r width + c] * x[c] in every lane (dense) */
static inline __attribute__((always_inline)) void dense_products(int64_t rows, int64_t width, const lanes_t *values,
                                                                  const lanes_t *x, lanes_t *out) {
    for (int64_t r = 0; r < rows; r++) {
        lanes_t acc = {0.0};
        const lanes_t *v = values + r * width;
#pragma GCC unroll 8
        for (int64_t c = 0; c < width; c++) acc += v[c] * x[c];
        out[r] = acc;
    }
}

typedef struct {  /* one block's lanes */
    lanes_t *pv, *mv, *p, *p_next, *z, *w, *y_ring, *u_ring;
} block_state;

static void zero_lane(lanes_t *array, int64_t rows, int l) {
    for (int64_t r = 0; r < rows; r++) array[r][l] = 0.0;
}

typedef struct {  /* each lane's drive: road and crosswind */
    lanes_t s, carry, ds, lap, inverse, zone_lap, end;  /* end: last + 1, where the interpolation stops */
    const double *table[LANES], *edges[LANES], *forces[LANES];
    int64_t last[LANES], edge_count[LANES], edge_count_max;
    lanes_t edge_rows[EDGE_ROWS];  /* edge i of every lane (infinite past its last), up to EDGE_ROWS edges */
    lanes_t force_rows[EDGE_ROWS];  /* the force from edge i on of every lane (0 past its last) */
    int same_lap;  /* every lane's zones repeat with its road's lap: the road's wrapped arc length serves both */
} lane_drives;

static void drives_of(const batch_args *a, const int64_t *drive, lane_drives *d) {
    memset(d, 0, sizeof(*d));
    for (int l = 0; l < LANES; l++) {
        const double *road = a->roads + 5 * drive[l], *zone = a->zones + 3 * drive[l];
        d->ds[l] = road[0];
        d->lap[l] = road[1];
        d->table[l] = a->tables + (int64_t)road[2];
        d->last[l] = (int64_t)road[3];
        d->inverse[l] = road[4];
        d->zone_lap[l] = zone[0];
        d->edges[l] = a->edges + (int64_t)zone[1];
        d->forces[l] = a->forces + (int64_t)zone[1];
        d->edge_count[l] = (int64_t)zone[2];
        d->end[l] = (double)(d->last[l] + 1);
        if (d->edge_count[l] > d->edge_count_max) d->edge_count_max = d->edge_count[l];
    }
    for (int64_t i = 0; i < EDGE_ROWS && i < d->edge_count_max; i++)
        for (int l = 0; l < LANES; l++) {
            d->edge_rows[i][l] = i < d->edge_count[l] ? d->edges[l][i] : INFINITY;
            d->force_rows[i][l] = i < d->edge_count[l] ? d->forces[l][i] : 0.0;
        }
    d->same_lap = 1;
    for (int l = 0; l < LANES; l++) d->same_lap &= d->zone_lap[l] == d->lap[l];
}

/* floor(pos) of every lane where 0 <= pos < 2^51 (exact: the nearest integer, one less where that is above) */
static inline __attribute__((always_inline)) lanes_t floor_lanes(lanes_t pos) {
    const lanes_t magic = {0x1p52, 0x1p52, 0x1p52, 0x1p52}, one = {1.0, 1.0, 1.0, 1.0}, zero = {0.0};
    lanes_t nearest = (pos + magic) - magic;
    return nearest - where(nearest > pos, one, zero);
}

/* the integer value of every lane of whole numbers in [0, 2^52) (its bits above 2^52's) */
static inline __attribute__((always_inline)) mask_t whole_lanes(lanes_t whole) {
    const lanes_t magic = {0x1p52, 0x1p52, 0x1p52, 0x1p52};
    return (mask_t)(whole + magic) - (mask_t)magic;
}

/* wrapped() of every lane: s - lap on the second lap, s on the first (or without a lap), fmod beyond */
static inline __attribute__((always_inline)) lanes_t wrapped_lanes(lanes_t s, lanes_t lap) {
    const lanes_t zero = {0.0};
    mask_t has = lap > zero, beyond = has & (s >= lap + lap);
    lanes_t x = s - where(has & (s >= lap), lap, zero);  /* s - 0 = s, and s - lap is exact below 2 lap */
    if (any(beyond))
        for (int l = 0; l < LANES; l++)
            if (beyond[l]) x[l] = wrapped(s[l], lap[l]);
    return x;
}

/* The road inputs of every lane at its arc length s (curvature, crosswind), then s advanced by V Ts */
static inline __attribute__((always_inline)) void road_inputs(lane_drives *d, lanes_t *kappa, lanes_t *force) {
    lanes_t x = wrapped_lanes(d->s, d->lap), pos = x * d->inverse, low, high;
    const lanes_t zero = {0.0};
    mask_t inside = (pos >= zero) & (pos < d->end);  /* then 0 <= int(pos) <= last */
    lanes_t whole = floor_lanes(where(inside, pos, zero));  /* int(pos) inside (pos >= 0), else 0 */
    mask_t j = whole_lanes(whole);
    for (int l = 0; l < LANES; l++) {
        low[l] = d->table[l][j[l]];
        high[l] = d->table[l][j[l] + 1];
    }
    lanes_t frac = pos - whole;
    lanes_t k = low * (1.0 - frac) + high * frac;  /* as curvature() */
    if (any(~inside))
        for (int l = 0; l < LANES; l++)
            if (!inside[l]) k[l] = curvature(x[l], d->table[l], d->last[l], d->inverse[l]);
    *kappa = k;
    if (d->edge_count_max > 0 && d->edge_count_max <= EDGE_ROWS) {  /* the force from the last edge at or before x */
        lanes_t xz = d->same_lap ? x : wrapped_lanes(d->s, d->zone_lap), f = zero;  /* (the edges ascend) */
        for (int64_t i = 0; i < d->edge_count_max; i++) f = where(d->edge_rows[i] <= xz, d->force_rows[i], f);
        *force = f;
    } else if (d->edge_count_max > 0) {  /* the segment: how many edges lie at or before x, less one */
        lanes_t xz = wrapped_lanes(d->s, d->zone_lap), edge;
        mask_t segment = (mask_t){0} - 1;
        for (int64_t i = 0; i < d->edge_count_max; i++) {
            if (i < EDGE_ROWS) {
                edge = d->edge_rows[i];
            } else {
                for (int l = 0; l < LANES; l++) edge[l] = i < d->edge_count[l] ? d->edges[l][i] : INFINITY;
            }
            segment -= edge <= xz;
        }
        for (int l = 0; l < LANES; l++) (*force)[l] = segment[l] >= 0 ? d->forces[l][segment[l]] : 0.0;
    }
    lanes_t increment = d->ds - d->carry;  /* the engine's compensated sum of V Ts */
    lanes_t after = d->s + increment;
    d->carry = (after - d->s) - increment;
    d->s = after;
}

/* One block of LANES runs through all their samples; n_p, width and n_z are constants in the common layouts'
 * copies below (their loops unrolled), the arithmetic the same in every copy. */
static inline __attribute__((always_inline)) void step_block_body(const batch_args *a, int64_t first, int used,
                                                                   block_state *b, const int64_t n_p,
                                                                   const int64_t width, const int64_t n_z) {
    const int64_t ring = a->ring;
    const int64_t p_entries = n_p * width, m_entries = a->m_ptr[n_z];
    int64_t length[LANES] = {0}, drive[LANES] = {0}, act[LANES] = {0}, sen[LANES] = {0}, horizon = 0;
    const lanes_t zero = {0.0};
    lanes_t total = zero, chunk = zero, largest = zero, limit_lanes = zero;
    mask_t live_mask = {0}, length_lanes = {0};
    int remaining = 0;
    memset(b->pv, 0, sizeof(lanes_t) * p_entries);
    memset(b->mv, 0, sizeof(lanes_t) * m_entries);
    memset(b->p, 0, sizeof(lanes_t) * width);
    memset(b->z, 0, sizeof(lanes_t) * n_z);
    memset(b->y_ring, 0, sizeof(lanes_t) * ring);
    memset(b->u_ring, 0, sizeof(lanes_t) * ring);
    for (int l = 0; l < used; l++) {
        int64_t j = first + l;
        for (int64_t e = 0; e < p_entries; e++) b->pv[e][l] = a->p_values[j * p_entries + e];
        for (int64_t e = 0; e < m_entries; e++) b->mv[e][l] = a->m_values[a->m_of_run[j] * m_entries + e];
        length[l] = a->steps[j];
        drive[l] = a->drive_of_run[j];
        act[l] = a->act[j];
        sen[l] = a->sen[j];
        limit_lanes[l] = a->limits[j];
        length_lanes[l] = length[l];
        live_mask[l] = length[l] > 0 ? -1 : 0;
        remaining += length[l] > 0;
        if (length[l] > horizon) horizon = length[l];
    }
    for (int l = used; l < LANES; l++) drive[l] = drive[0];  /* an idle lane looks up a real drive */
    lane_drives drives;
    drives_of(a, drive, &drives);
    int64_t slot = 0, in_chunk = 0;
    lanes_t *y_now = b->p + 3, *y_m = b->z + n_z - 1, *u = b->w + n_z - 1, *u_a = b->p + n_p;
    for (int64_t k = 0; k < horizon && remaining > 0; k++) {
        lanes_t y = *y_now, magnitude = (lanes_t)((mask_t)y & ~((mask_t){0} + INT64_MIN));  /* |y| */
        mask_t counted = live_mask & (k < length_lanes), ok = magnitude <= limit_lanes;  /* NaN: not ok */
        if (any(live_mask & ~counted) || any(counted & ~ok)) {  /* a lane ends here: one by one */
            for (int l = 0; l < used; l++) {
                if (!live_mask[l]) continue;
                if (k >= length[l]) {
                    live_mask[l] = 0;
                    remaining--;
                } else if (!ok[l]) {
                    a->ended[first + l] = k;
                    live_mask[l] = 0;
                    remaining--;
                    zero_lane(b->p, width, l);  /* no overflow in the samples the lane still steps */
                    zero_lane(b->z, n_z, l);
                    zero_lane(b->y_ring, ring, l);
                    zero_lane(b->u_ring, ring, l);
                }
            }
            counted = live_mask;
        }
        chunk += where(counted, y * y, zero);
        largest = where(counted & (magnitude > largest), magnitude, largest);
        if (ring == 1) {  /* no delays */
            *y_m = *y_now;
        } else {
            b->y_ring[slot] = *y_now;
            for (int l = 0; l < LANES; l++) {
                int64_t back = slot - sen[l];
                (*y_m)[l] = k >= sen[l] ? b->y_ring[back < 0 ? back + ring : back][l] : 0.0;
            }
        }
        road_inputs(&drives, b->p + n_p + 1, b->p + n_p + 2);
        if (++in_chunk == a->chunk_steps) {  /* the numpy loop adds its sums of squares up chunk by chunk */
            in_chunk = 0;
            total += chunk;
            chunk = zero;
        }
        products(n_z, a->m_ptr, a->m_cols, b->mv, b->z, b->w);
        if (ring == 1) {
            *u_a = *u;
        } else {
            b->u_ring[slot] = *u;
            for (int l = 0; l < LANES; l++) {
                int64_t back = slot - act[l];
                (*u_a)[l] = k >= act[l] ? b->u_ring[back < 0 ? back + ring : back][l] : 0.0;
            }
        }
        dense_products(n_p, width, b->pv, b->p, b->p_next);
        for (int64_t r = 0; r < n_p; r++) b->p[r] = b->p_next[r];
        for (int64_t r = 0; r + 1 < n_z; r++) b->z[r] = b->w[r];
        slot = slot + 1 < ring ? slot + 1 : 0;
    }
    for (int l = 0; l < used; l++) {
        a->sum_y2[first + l] = total[l] + chunk[l];
        a->max_y[first + l] = largest[l];
    }
}

__attribute__((target_clones("avx2", "default")))
static void step_block(const batch_args *a, int64_t first, int used, block_state *b) {
    step_block_body(a, first, used, b, a->n_p, a->width, a->n_z);
}

/* the layouts of the built-in controllers on the path-frame plant (4 states; 5 with a steering lag): pd (one
 * controller state, n_z = 2), pd+dob (eight, n_z = 9), pd+cdob (nine, n_z = 10) */
#define STEP_BLOCK_OF(N_P, N_Z)                                                                      \
    __attribute__((target_clones("avx2", "default")))                                                \
    static void step_block_##N_P##_##N_Z(const batch_args *a, int64_t first, int used, block_state *b) { \
        step_block_body(a, first, used, b, N_P, N_P + 3, N_Z);                                       \
    }
STEP_BLOCK_OF(4, 2)
STEP_BLOCK_OF(4, 9)
STEP_BLOCK_OF(5, 2)
STEP_BLOCK_OF(5, 9)
STEP_BLOCK_OF(4, 10)
STEP_BLOCK_OF(5, 10)

typedef void (*step_block_fn)(const batch_args *, int64_t, int, block_state *);

static step_block_fn step_block_for(const batch_args *a) {
    if (a->width == a->n_p + 3) {
        if (a->n_p == 4 && a->n_z == 2) return step_block_4_2;
        if (a->n_p == 4 && a->n_z == 9) return step_block_4_9;
        if (a->n_p == 5 && a->n_z == 2) return step_block_5_2;
        if (a->n_p == 5 && a->n_z == 9) return step_block_5_9;
        if (a->n_p == 4 && a->n_z == 10) return step_block_4_10;
        if (a->n_p == 5 && a->n_z == 10) return step_block_5_10;
    }
    return step_block;
}

/* Step every run; returns 0, or -1 when the work space could not be allocated. */
int batch_step_runs(const batch_args *a) {
    const int64_t p_entries = a->n_p * a->width, m_entries = a->m_ptr[a->n_z];
    int64_t count = p_entries + m_entries + a->width + a->n_p + 2 * a->n_z + 2 * a->ring;
    lanes_t *space = NULL;
    if (posix_memalign((void **)&space, sizeof(lanes_t), sizeof(lanes_t) * (size_t)count) != 0) return -1;
    block_state b;
    b.pv = space;
    b.mv = b.pv + p_entries;
    b.p = b.mv + m_entries;
    b.p_next = b.p + a->width;
    b.z = b.p_next + a->n_p;
    b.w = b.z + a->n_z;
    b.y_ring = b.w + a->n_z;
    b.u_ring = b.y_ring + a->ring;
    step_block_fn step = step_block_for(a);
    for (int64_t first = 0; first < a->runs; first += LANES) {
        int64_t used = a->runs - first < LANES ? a->runs - first : LANES;
        step(a, first, (int)used, &b);
    }
    free(space);
    return 0;
}
