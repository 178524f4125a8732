/* Actuator network evaluated inside MuJoCo's physics step, as the mjcb_control callback.
 *
 * Same model as legged_lbc/actuators/network.py (NetActuator): per (env, joint) a ring buffer of
 * (position error, velocity) samples at the physics rate, read at the net's history offsets (linear
 * interpolation between neighbouring samples), a softsign MLP (normalization folded into the first and
 * last layers), the effort-limit clip and the env's motor-strength scale. Running it here lets the
 * physics threads of mujoco.rollout evaluate it in parallel, without the GIL and without a round trip
 * to Python per physics step.
 *
 * Which env a call belongs to: the model carries nuserdata >= 2 and the caller passes, per env and step,
 * userdata[0] = context slot + 1 (0: callback inactive) and userdata[1] = env index. The control vector's
 * ctrl holds the joint targets (at the actuators' ctrl addresses); the callback overwrites them with
 * torques, and logs each physics step's torques in a caller-owned buffer (for the reported actuator
 * forces and the benchmark's replay).
 *
 * PD blend (a drive curriculum): where the caller-owned weight w = *pd_weight is not 0, the torque is
 * (1 - w) * net + w * clip(kp (target - q) - kd qd), before the motor-strength scale; w = 0 leaves the net's torque
 * untouched (bit for bit).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define MAX_SLOTS 64
#define MAX_JOINTS 64
#define MAX_WIDTH 128
#define MAX_LAYERS 8

typedef struct {
  int num_envs, num_joints, num_lags, hist_size, num_layers, max_substeps;
  int lag0[16], lag1[16];
  float lagw[16];
  int dims[MAX_LAYERS + 1];          /* dims[0] = 2 * num_lags inputs ... dims[num_layers] = 1 */
  float* weights[MAX_LAYERS];        /* (in, out) row-major */
  float* biases[MAX_LAYERS];
  int qpos_adr[MAX_JOINTS], qvel_adr[MAX_JOINTS], ctrl_adr[MAX_JOINTS];
  double effort[MAX_JOINTS];
  double kp[MAX_JOINTS], kd[MAX_JOINTS];
  const double* pd_weight;           /* caller-owned scalar: the ideal PD share of the torque (0: the net alone) */
  float* hist;                       /* (E, H, J, 2) */
  int* ptr;                          /* (E,) */
  unsigned char* pending;            /* (E,) refill the history with the next sample */
  double* scale;                     /* caller-owned (E, J) motor-strength scale */
  double* torque_log;                /* caller-owned (E, max_substeps, J) */
  int* step_count;                   /* caller-owned (E,) physics steps logged since the caller zeroed it */
} NetContext;

static NetContext* contexts[MAX_SLOTS];

/* The common hidden width (Hwangbo et al.), two rows (joints) at a time: constant bounds keep the 2 x 32
 * accumulators in vector registers and give the FMA units independent chains. */
static void layer32x2(const float* restrict in0, const float* restrict in1, int n_in, const float* restrict wt,
                      const float* restrict bias, float* restrict out0, float* restrict out1) {
  float a0[32], a1[32];
  for (int o = 0; o < 32; o++) a0[o] = a1[o] = bias[o];
  for (int i = 0; i < n_in; i++) {
    const float x0 = in0[i], x1 = in1[i];
    const float* restrict row = wt + (size_t)i * 32;
    for (int o = 0; o < 32; o++) {
      a0[o] += x0 * row[o];
      a1[o] += x1 * row[o];
    }
  }
  for (int o = 0; o < 32; o++) { out0[o] = a0[o]; out1[o] = a1[o]; }
}

/* Push one sample for env e and return its torques (clipped, scaled) in tau[J]. */
static void eval_env(NetContext* c, int e, const double* target, const double* q, const double* qd,
                     double* tau, int scaled) {
  int J = c->num_joints, H = c->hist_size, K = c->num_lags;
  float* hist = c->hist + (size_t)e * H * J * 2;
  int p = (c->ptr[e] + 1) % H;
  c->ptr[e] = p;
  float* slot = hist + (size_t)p * J * 2;
  for (int j = 0; j < J; j++) {
    slot[2 * j] = (float)(target[j] - q[j]);
    slot[2 * j + 1] = (float)qd[j];
  }
  if (c->pending[e]) {
    for (int h = 0; h < H; h++)
      if (h != p) memcpy(hist + (size_t)h * J * 2, slot, sizeof(float) * J * 2);
    c->pending[e] = 0;
  }
  float a[MAX_JOINTS][MAX_WIDTH], b[MAX_JOINTS][MAX_WIDTH];
  const float* s0[16];
  const float* s1[16];
  for (int k = 0; k < K; k++) {
    s0[k] = hist + (size_t)(((p - c->lag0[k]) % H + H) % H) * J * 2;
    s1[k] = hist + (size_t)(((p - c->lag1[k]) % H + H) % H) * J * 2;
  }
  for (int j = 0; j < J; j++)
    for (int f = 0; f < 2; f++)
      for (int k = 0; k < K; k++) {
        float v = s0[k][2 * j + f];
        if (c->lagw[k] != 0.0f) v = v * (1.0f - c->lagw[k]) + s1[k][2 * j + f] * c->lagw[k];
        a[j][f * K + k] = v;
      }
  /* Weights are stored transposed, (in, out): the inner loops run over outputs and vectorize. */
  float (*in)[MAX_WIDTH] = a;
  float (*out)[MAX_WIDTH] = b;
  for (int l = 0; l < c->num_layers; l++) {
    int n_in = c->dims[l], n_out = c->dims[l + 1];
    const float* wt = c->weights[l];
    const float* bias = c->biases[l];
    int j = 0;
    if (n_out == 32)
      for (; j + 1 < J; j += 2) layer32x2(in[j], in[j + 1], n_in, wt, bias, out[j], out[j + 1]);
    if (n_out == 1) {   /* the output layer: a dot product per joint, 4 partial sums */
      for (; j < J; j++) {
        float acc[4] = {0.0f, 0.0f, 0.0f, 0.0f};
        int i = 0;
        for (; i + 3 < n_in; i += 4)
          for (int u = 0; u < 4; u++) acc[u] += in[j][i + u] * wt[i + u];
        for (; i < n_in; i++) acc[0] += in[j][i] * wt[i];
        out[j][0] = bias[0] + ((acc[0] + acc[1]) + (acc[2] + acc[3]));
      }
    }
    for (; j < J; j++) {
      float acc[MAX_WIDTH];
      for (int o = 0; o < n_out; o++) acc[o] = bias[o];
      for (int i = 0; i < n_in; i++) {
        const float x = in[j][i];
        const float* row = wt + (size_t)i * n_out;
        for (int o = 0; o < n_out; o++) acc[o] += x * row[o];
      }
      for (int o = 0; o < n_out; o++) out[j][o] = acc[o];
    }
    if (l + 1 < c->num_layers)
      for (j = 0; j < J; j++)
        for (int o = 0; o < n_out; o++) out[j][o] = out[j][o] / (1.0f + fabsf(out[j][o]));
    float (*t)[MAX_WIDTH] = in; in = out; out = t;
  }
  for (int j = 0; j < J; j++) {
    double torque = (double)in[j][0];
    double lim = c->effort[j];
    if (lim > 0) torque = torque > lim ? lim : (torque < -lim ? -lim : torque);
    if (c->pd_weight && *c->pd_weight != 0.0) {
      const double w = *c->pd_weight;
      double pd = c->kp[j] * (target[j] - q[j]) - c->kd[j] * qd[j];
      if (lim > 0) pd = pd > lim ? lim : (pd < -lim ? -lim : pd);
      torque = (1.0 - w) * torque + w * pd;
    }
    if (scaled && c->scale) torque *= c->scale[(size_t)e * J + j];
    tau[j] = torque;
  }
}

/* The mjcb_control callback: active only where userdata tags the data with a live context. */
void lbc_net_control(const mjModel* m, mjData* d) {
  if (m->nuserdata < 2) return;
  int slot = (int)d->userdata[0] - 1;
  if (slot < 0 || slot >= MAX_SLOTS || !contexts[slot]) return;
  NetContext* c = contexts[slot];
  int e = (int)d->userdata[1];
  if (e < 0 || e >= c->num_envs) return;
  double target[MAX_JOINTS], q[MAX_JOINTS], qd[MAX_JOINTS], tau[MAX_JOINTS];
  for (int j = 0; j < c->num_joints; j++) {
    target[j] = d->ctrl[c->ctrl_adr[j]];
    q[j] = d->qpos[c->qpos_adr[j]];
    qd[j] = d->qvel[c->qvel_adr[j]];
  }
  eval_env(c, e, target, q, qd, tau, 1);
  int s = c->step_count ? c->step_count[e] : c->max_substeps;
  for (int j = 0; j < c->num_joints; j++) {
    int a = c->ctrl_adr[j];
    if (m->actuator_ctrllimited[a]) {   /* what MuJoCo applies: the ctrl range clamps a scaled torque */
      const mjtNum lo = m->actuator_ctrlrange[2 * a], hi = m->actuator_ctrlrange[2 * a + 1];
      tau[j] = tau[j] < lo ? lo : (tau[j] > hi ? hi : tau[j]);
    }
    d->ctrl[a] = tau[j];
    if (s < c->max_substeps) c->torque_log[((size_t)e * c->max_substeps + s) * c->num_joints + j] = tau[j];
  }
  if (s < c->max_substeps) c->step_count[e] = s + 1;
}

/* Create a context; returns its slot (>= 0) or a negative error code. Weights are copied. */
int lbc_net_create(int num_envs, int num_joints, int num_lags, const int* lag0, const int* lag1,
                   const float* lagw, int num_layers, const int* dims, const float* weights,
                   const float* biases, const double* effort, const int* qpos_adr, const int* qvel_adr,
                   const int* ctrl_adr, int max_substeps, double* scale, double* torque_log,
                   int* step_count, const double* kp, const double* kd, const double* pd_weight) {
  if (num_joints > MAX_JOINTS || num_lags > 16 || num_layers > MAX_LAYERS || num_lags < 1) return -2;
  for (int l = 0; l <= num_layers; l++)
    if (dims[l] > MAX_WIDTH || dims[l] < 1) return -3;
  if (dims[0] != 2 * num_lags || dims[num_layers] != 1) return -4;
  int slot = -1;
  for (int i = 0; i < MAX_SLOTS; i++)
    if (!contexts[i]) { slot = i; break; }
  if (slot < 0) return -1;
  NetContext* c = (NetContext*)calloc(1, sizeof(NetContext));
  if (!c) return -5;
  c->num_envs = num_envs; c->num_joints = num_joints; c->num_lags = num_lags;
  c->num_layers = num_layers; c->max_substeps = max_substeps;
  int H = 1;
  for (int k = 0; k < num_lags; k++) {
    c->lag0[k] = lag0[k]; c->lag1[k] = lag1[k]; c->lagw[k] = lagw[k];
    if (lag1[k] + 1 > H) H = lag1[k] + 1;
  }
  c->hist_size = H;
  const float* w = weights;
  const float* b = biases;
  for (int l = 0; l < num_layers; l++) {
    c->dims[l] = dims[l];
    size_t nw = (size_t)dims[l] * dims[l + 1];
    c->weights[l] = (float*)malloc(sizeof(float) * nw);
    c->biases[l] = (float*)malloc(sizeof(float) * dims[l + 1]);
    for (int o = 0; o < dims[l + 1]; o++)      /* (out, in) -> (in, out) */
      for (int i = 0; i < dims[l]; i++) c->weights[l][(size_t)i * dims[l + 1] + o] = w[(size_t)o * dims[l] + i];
    memcpy(c->biases[l], b, sizeof(float) * dims[l + 1]);
    w += nw; b += dims[l + 1];
  }
  c->dims[num_layers] = dims[num_layers];
  for (int j = 0; j < num_joints; j++) {
    c->effort[j] = effort ? effort[j] : 0.0;
    c->qpos_adr[j] = qpos_adr[j]; c->qvel_adr[j] = qvel_adr[j]; c->ctrl_adr[j] = ctrl_adr[j];
    c->kp[j] = kp ? kp[j] : 0.0; c->kd[j] = kd ? kd[j] : 0.0;
  }
  c->pd_weight = pd_weight;
  c->hist = (float*)calloc((size_t)num_envs * H * num_joints * 2, sizeof(float));
  c->ptr = (int*)calloc(num_envs, sizeof(int));
  c->pending = (unsigned char*)malloc(num_envs);
  memset(c->pending, 1, num_envs);
  c->scale = scale; c->torque_log = torque_log; c->step_count = step_count;
  contexts[slot] = c;
  return slot;
}

void lbc_net_free(int slot) {
  if (slot < 0 || slot >= MAX_SLOTS || !contexts[slot]) return;
  NetContext* c = contexts[slot];
  contexts[slot] = NULL;
  for (int l = 0; l < c->num_layers; l++) { free(c->weights[l]); free(c->biases[l]); }
  free(c->hist); free(c->ptr); free(c->pending); free(c);
}

void lbc_net_reset(int slot, const int* env_ids, int n) {
  if (slot < 0 || slot >= MAX_SLOTS || !contexts[slot]) return;
  for (int i = 0; i < n; i++) contexts[slot]->pending[env_ids[i]] = 1;
}

/* One physics step for all envs outside MuJoCo (inputs (E, J) row-major): torques into tau (E, J),
 * without the motor-strength scale (as NetActuator.compute_torque). */
void lbc_net_eval(int slot, const double* target, const double* q, const double* qd, double* tau) {
  if (slot < 0 || slot >= MAX_SLOTS || !contexts[slot]) return;
  NetContext* c = contexts[slot];
  int J = c->num_joints;
  for (int e = 0; e < c->num_envs; e++)
    eval_env(c, e, target + (size_t)e * J, q + (size_t)e * J, qd + (size_t)e * J, tau + (size_t)e * J, 0);
}
