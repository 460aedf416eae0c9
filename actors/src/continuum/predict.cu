// The continuum robot's learned forward models, one row (one input) per GPU thread.
//
// The same arithmetic as the CPU path in `model.rs` (`ForwardModel::predict`): the network is
// `Linear, ELU, ..., Linear` with PyTorch's `[out, in]` weights; the ANODE integrates its field
// `z' = f([z, u~])` from `z(0) = 0` over [0, 1] with RK4 or ABM4 (RK4 start), the MLP maps
// `u~ -> x~`, the NARX `[x~_t, u~_t] -> x~_{t+1}`. Tips come out de-normalised, in metres.
//
// It compiles as CUDA (NVRTC, with `continuum_predict` as the kernel) and, outside CUDA, as
// plain C++ with `predict_row` called in a loop: the test suite runs the same source on the
// CPU that way, on machines without a GPU (`gpu_kernel_tests.rs`).
//
// Layouts:
// - meta: [kind, method, steps, layers, dims[0], ..., dims[layers]] (kind 0 ANODE, 1 MLP,
//   2 NARX; method 0 RK4, 1 ABM4);
// - params: per layer, its weight [out][in] row-major, then its bias [out];
// - norm: u_offset[3], u_scale[3], x_offset[3], x_scale[3];
// - x, u, out: rows x 3.
//
// MAXW (widest layer) and MAXS (the ODE state, 3 + p) size the per-thread arrays; they are set
// per model when the source is compiled.

#ifndef MAXW
#define MAXW 256
#endif
#ifndef MAXS
#define MAXS 136
#endif

#ifndef __CUDACC__
#include <math.h>
#define __device__
#define __restrict__
#endif

#define KIND_ANODE 0
#define KIND_NARX 2
#define METHOD_RK4 0

__device__ static float elu(float v) { return v > 0.0f ? v : expm1f(v); }

// One evaluation of the network: `in` (dims[0]) to `out` (dims[layers]), through `a` and `b`.
__device__ static void net_forward(const int *dims, int layers, const float *__restrict__ params,
                                   const float *in, float *out, float *a, float *b) {
    const float *src = in;
    int offset = 0;
    for (int k = 0; k < layers; ++k) {
        const int n_in = dims[k], n_out = dims[k + 1];
        const float *w = params + offset;
        const float *bias = w + n_in * n_out;
        const int last = k + 1 == layers;
        float *dst = last ? out : (k % 2 == 0 ? a : b);
        for (int o = 0; o < n_out; ++o) {
            const float *row = w + o * n_in;
            float s = bias[o];
            for (int i = 0; i < n_in; ++i) s = fmaf(row[i], src[i], s);
            dst[o] = last ? s : elu(s);
        }
        src = dst;
        offset += n_in * n_out + n_out;
    }
}

struct Field {
    const int *dims;
    int layers;
    const float *params;
    int state;
    float ut[3];
    float in[MAXS + 3];
    float a[MAXW];
    float b[MAXW];
};

// dz = f([z, u~]).
__device__ static void field(struct Field *f, const float *z, float *dz) {
    for (int i = 0; i < f->state; ++i) f->in[i] = z[i];
    for (int i = 0; i < 3; ++i) f->in[f->state + i] = f->ut[i];
    net_forward(f->dims, f->layers, f->params, f->in, dz, f->a, f->b);
}

// out = z + sum of c[j] * v[j], j < n.
__device__ static void combine(int len, const float *z, int n, const float *c,
                               const float *const *v, float *out) {
    for (int i = 0; i < len; ++i) {
        float s = z[i];
        for (int j = 0; j < n; ++j) s += c[j] * v[j][i];
        out[i] = s;
    }
}

// One RK4 step of size h from z, with k1 = f(z) given; z is replaced.
__device__ static void rk4_step(struct Field *f, float h, float *z, const float *k1, float *k2,
                                float *k3, float *k4, float *stage) {
    const int n = f->state;
    float c;
    c = 0.5f * h;
    combine(n, z, 1, &c, &k1, stage);
    field(f, stage, k2);
    const float *v2 = k2;
    combine(n, z, 1, &c, &v2, stage);
    field(f, stage, k3);
    const float *v3 = k3;
    c = h;
    combine(n, z, 1, &c, &v3, stage);
    field(f, stage, k4);
    const float cs[4] = {h / 6.0f, h / 3.0f, h / 3.0f, h / 6.0f};
    const float *vs[4] = {k1, k2, k3, k4};
    combine(n, z, 4, cs, vs, stage);
    for (int i = 0; i < n; ++i) z[i] = stage[i];
}

// The ANODE's tip state z(1) (normalised), into z.
__device__ static void anode_solve(struct Field *f, int method, int steps, float *z) {
    float stage[MAXS], k1[MAXS], k2[MAXS], k3[MAXS], k4[MAXS], history[4][MAXS];
    const int n = f->state;
    const float h = 1.0f / (float)steps;
    for (int i = 0; i < n; ++i) z[i] = 0.0f;
    if (method == METHOD_RK4) {
        for (int s = 0; s < steps; ++s) {
            field(f, z, k1);
            rk4_step(f, h, z, k1, k2, k3, k4, stage);
        }
        return;
    }
    // ABM4 (PECE); history[j] is rotated by index: `newest` holds f at the current point.
    int newest = 0, known = 1;
    field(f, z, history[0]);
    for (int s = 0; s < steps; ++s) {
        if (known < 4) {
            rk4_step(f, h, z, history[newest], k2, k3, k4, stage);
        } else {
            const float *f0 = history[newest], *f1 = history[(newest + 3) % 4],
                        *f2 = history[(newest + 2) % 4], *f3 = history[(newest + 1) % 4];
            const float cp[4] = {55.0f * h / 24.0f, -59.0f * h / 24.0f, 37.0f * h / 24.0f,
                                 -9.0f * h / 24.0f};
            const float *vp[4] = {f0, f1, f2, f3};
            combine(n, z, 4, cp, vp, stage);
            field(f, stage, k1);
            const float cc[4] = {9.0f * h / 24.0f, 19.0f * h / 24.0f, -5.0f * h / 24.0f,
                                 h / 24.0f};
            const float *vc[4] = {k1, f0, f1, f2};
            combine(n, z, 4, cc, vc, stage);
            for (int i = 0; i < n; ++i) z[i] = stage[i];
        }
        if (s + 1 < steps) {
            newest = (newest + 1) % 4;
            field(f, z, history[newest]);
            known = known < 4 ? known + 1 : 4;
        }
    }
}

// The tip predicted for row `row`.
__device__ void predict_row(const int *__restrict__ meta, const float *__restrict__ params,
                            const float *__restrict__ norm, const float *__restrict__ x,
                            const float *__restrict__ u, float *__restrict__ out, int row) {
    const int kind = meta[0], method = meta[1], steps = meta[2] > 0 ? meta[2] : 1;
    struct Field f;
    f.layers = meta[3];
    f.dims = meta + 4;
    f.params = params;
    f.state = f.dims[f.layers];
    for (int i = 0; i < 3; ++i) f.ut[i] = (u[3 * row + i] - norm[i]) * norm[3 + i];
    float tip[MAXS];
    if (kind == KIND_ANODE) {
        anode_solve(&f, method, steps, tip);
    } else {
        int c = 0;
        if (kind == KIND_NARX) {
            for (int i = 0; i < 3; ++i) f.in[i] = (x[3 * row + i] - norm[6 + i]) * norm[9 + i];
            c = 3;
        }
        for (int i = 0; i < 3; ++i) f.in[c + i] = f.ut[i];
        net_forward(f.dims, f.layers, f.params, f.in, tip, f.a, f.b);
    }
    for (int i = 0; i < 3; ++i) out[3 * row + i] = tip[i] / norm[9 + i] + norm[6 + i];
}

#ifdef __CUDACC__
extern "C" __global__ void continuum_predict(const int *meta, const float *params,
                                             const float *norm, const float *x, const float *u,
                                             float *out, int rows) {
    const int row = blockIdx.x * blockDim.x + threadIdx.x;
    if (row < rows) predict_row(meta, params, norm, x, u, out, row);
}
#endif
