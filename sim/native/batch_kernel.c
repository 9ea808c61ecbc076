/* Native kernel of the batched engine (sim/batch.py): many pymunk spaces stepped in one call, and
 * many LIDAR scans cast in one call.
 *
 * Physics. Each rover of a batch has its own pymunk Space (so chipmunk's arbiter order, and with
 * it every bit, is the reference env's). pymunk is a cffi binding of chipmunk, and the chipmunk
 * functions are exported by pymunk's extension module; sim/batch.py hands their addresses to
 * rb_init. rb_step_spaces then calls cpSpaceStep for every space of the batch, where the reference
 * calls pymunk's Space.step once per space from Python (a wrapper that only adds bookkeeping for
 * bodies added while locked; the engine adds none). The rover's velocity update, a Python
 * callback in the reference (sim/rover.py, Rover._velocity_update / _chord_velocity), is
 * rb_velocity here: the same double operations in the same order,
 *     half = 0.5 * omega * dt;  speed = v * (half != 0 ? sin(half) / half : 1);
 *     mid = angle + half;  velocity = (speed * cos(mid), speed * sin(mid));  angular = omega,
 * with libm's sin and cos, which are what Python's math.sin / math.cos call. They are called
 * through volatile pointers so that the compiler can neither fuse sin/cos into sincos nor
 * evaluate them any other way. The build has -ffp-contract=off and no fast-math (no FMA).
 * Collision callbacks (the rover's collision monitor) stay pymunk's Python callbacks: chipmunk
 * calls them from inside cpSpaceStep as it does for Space.step; the library is loaded with
 * ctypes.PyDLL, so the GIL is held throughout.
 *
 * The set-point (v, omega) of the space being stepped is passed to rb_velocity through two
 * statics: each space has exactly one body with this velocity function (its rover), and
 * rb_step_spaces sets them before each cpSpaceStep. Not re-entrant; sim/batch.py holds a lock.
 *
 * LIDAR. rb_scan_batch runs rl_scan (sim/native/lidar_kernel.c, included below, the kernel
 * FastLidar uses) on an array of argument blocks: the same function on the same arguments as
 * one FastLidar.scan per rover, so the same bits, for one ctypes call per batch.
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime, for the optional phase timers */
#include "lidar_kernel.c"
#include <stddef.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

typedef struct {
    double x, y;
} rb_vect;

typedef void (*rb_space_step_fn)(void *space, double dt);
typedef void (*rb_set_vel_fn)(void *body, rb_vect v);
typedef void (*rb_set_ang_fn)(void *body, double w);
typedef double (*rb_get_angle_fn)(void *body);

static rb_space_step_fn p_space_step;
static rb_set_vel_fn p_set_velocity;
static rb_set_ang_fn p_set_angular_velocity;
static rb_get_angle_fn p_get_angle;
static double (*volatile p_sin)(double) = sin;
static double (*volatile p_cos)(double) = cos;
static double g_v, g_omega;

/* Addresses of cpSpaceStep, cpBodySetVelocity, cpBodySetAngularVelocity, cpBodyGetAngle. */
void rb_init(uint64_t space_step, uint64_t set_velocity, uint64_t set_angular_velocity, uint64_t get_angle) {
    p_space_step = (rb_space_step_fn)(uintptr_t)space_step;
    p_set_velocity = (rb_set_vel_fn)(uintptr_t)set_velocity;
    p_set_angular_velocity = (rb_set_ang_fn)(uintptr_t)set_angular_velocity;
    p_get_angle = (rb_get_angle_fn)(uintptr_t)get_angle;
}

/* cpBodyVelocityFunc of a rover: Rover._velocity_update in C (see the header). */
void rb_velocity(void *body, rb_vect gravity, double damping, double dt) {
    (void)gravity;
    (void)damping;
    double half = 0.5 * g_omega * dt;
    double speed = g_v * (half != 0.0 ? p_sin(half) / half : 1.0);
    double mid = p_get_angle(body) + half;
    rb_vect vel;
    vel.x = speed * p_cos(mid);
    vel.y = speed * p_sin(mid);
    p_set_velocity(body, vel);
    p_set_angular_velocity(body, g_omega);
}

/* The address of rb_velocity, for cpBodySetVelocityUpdateFunc. */
uint64_t rb_velocity_address(void) { return (uint64_t)(uintptr_t)&rb_velocity; }

/* `substeps` substeps of `count` spaces: set-point (vw[2i], vw[2i+1]) for space i, each step by
 * h[i]. The spaces are independent (one rover each), so their order does not matter; a space's
 * substeps run in order. sim/batch.py passes substeps = 1 when obstacles move between substeps
 * (their schedules are Python, WorldPhysics.move_obstacles). */
void rb_step_spaces(int64_t count, const uint64_t *spaces, const double *vw, const double *h, int64_t substeps) {
    for (int64_t i = 0; i < count; i++) {
        g_v = vw[2 * i];
        g_omega = vw[2 * i + 1];
        for (int64_t k = 0; k < substeps; k++) {
            p_space_step((void *)(uintptr_t)spaces[i], h[i]);
        }
    }
}

typedef struct {
    double l, b, r, t;
} rb_bb;

typedef rb_bb (*rb_shape_bb_fn)(void *shape);
typedef void (*rb_set_pos_fn)(void *body, rb_vect p);

typedef rb_vect (*rb_get_pos_fn)(void *body);

static rb_shape_bb_fn p_shape_bb;
static rb_set_pos_fn p_set_position;
static rb_get_pos_fn p_get_position;

/* Addresses of cpShapeGetBB, cpBodySetPosition and cpBodyGetPosition (for rb_physics). */
void rb_init_obstacles(uint64_t shape_bb, uint64_t set_position, uint64_t get_position) {
    p_shape_bb = (rb_shape_bb_fn)(uintptr_t)shape_bb;
    p_set_position = (rb_set_pos_fn)(uintptr_t)set_position;
    p_get_position = (rb_get_pos_fn)(uintptr_t)get_position;
}

/* Python's max(a, b) / min(a, b): the first argument unless the second compares greater/less. */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* Python's float % (float_rem): fmod, then the sign of the divisor. */
static double py_mod(double a, double b) {
    double mod = fmod(a, b);
    if (mod) {
        if ((b < 0) != (mod < 0)) {
            mod += b;
        }
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* An obstacle's schedule, 16 doubles: kind (0 MovingObstacle, 1 ScheduledGate), half_w, half_h,
 * a0, a1, b0, b1, speed, length, ux, uy, phase (phase_m or phase_s), closed_s, open_s, period, 0.
 * (length, unit and period are the values Python derived in __post_init__.) */
#define RB_OBSTACLE_DOUBLES 16

/* MovingObstacle.state / ScheduledGate.state (sim/worlds/world.py, features.py), operation for
 * operation: out = (x, y, vx, vy) at schedule time t. */
static void obstacle_state(const double *o, double t, double *out) {
    const double a0 = o[3], a1 = o[4], speed = o[7], length = o[8], ux = o[9], uy = o[10], phase = o[11];
    if (o[0] == 0.0) {
        double s = py_mod(phase + speed * t, 2.0 * length);
        if (s < length) {
            out[0] = a0 + ux * s, out[1] = a1 + uy * s, out[2] = speed * ux, out[3] = speed * uy;
            return;
        }
        double along = 2.0 * length - s;
        out[0] = a0 + ux * along, out[1] = a1 + uy * along, out[2] = -speed * ux, out[3] = -speed * uy;
        return;
    }
    const double closed_s = o[12], open_s = o[13], period = o[14];
    double travel = length / speed;
    double u = py_mod(phase + t, period);
    if (u < closed_s) {
        out[0] = a0, out[1] = a1, out[2] = 0.0, out[3] = 0.0;
        return;
    }
    u -= closed_s;
    if (u < travel) {
        double s = speed * u;
        out[0] = a0 + ux * s, out[1] = a1 + uy * s, out[2] = speed * ux, out[3] = speed * uy;
        return;
    }
    u -= travel;
    if (u < open_s) {
        out[0] = o[5], out[1] = o[6], out[2] = 0.0, out[3] = 0.0;
        return;
    }
    double s = length - speed * (u - open_s);
    out[0] = a0 + ux * s, out[1] = a1 + uy * s, out[2] = -speed * ux, out[3] = -speed * uy;
}

/* WorldPhysics.step's substep loop (sim/physics.py, move_obstacles + Space.step + time += h) for
 * `count` rovers, rover i: its space, rover shape, set-point vw[2i], vw[2i+1], substep h[i],
 * substeps[i], time[i] (in/out), and obstacles first[i] .. first[i+1]-1 of obst (schedules),
 * bodies (their chipmunk bodies) and clocks (in/out). The schedule memo of move_obstacles is a
 * pure cache (the state is a function of t), so computing each state afresh gives its values. */
/* pose[5i..5i+4] receives the rover's x, y before and x, y, angle after (cpBodyGetPosition /
 * cpBodyGetAngle: what Rover.pose returns), boxes[4j..4j+3] obstacle j's x, y, half_w, half_h
 * after (the rows of WorldPhysics.obstacle_boxes). */
/* The set-point of a control step (drive[6i..6i+5]: mode, lo, v_max, omega_max in rad/s, traction,
 * touching). Mode 0: Python applied Rover.command already and vw holds (v, omega). Modes 1 (indoor)
 * and 2 (field): the kernel does, from the raw action act[2i], act[2i+1], operation for operation:
 * FieldEnv._drive_action (mode 2: finite-or-0, clip to [lo, 1], times the traction), then
 * DriveLimits.scale (finite-or-0, clip, times v_max / omega_max) and Rover.command (the chord
 * velocity at once when the rover touches nothing); (v, omega) go back to Python through vw. */
static void set_point(void *rover, const double *act, const double *drive, double *vw, double h) {
    const double lo = drive[1];
    double a0 = act[0], a1 = act[1];
    if (drive[0] == 2.0) {
        double v = isfinite(a0) ? a0 : 0.0;
        a0 = py_min(py_max(v, lo), 1.0) * drive[4];
    }
    a0 = isfinite(a0) ? a0 : 0.0;
    a1 = isfinite(a1) ? a1 : 0.0;
    a0 = py_min(py_max(a0, lo), 1.0);
    a1 = py_min(py_max(a1, -1.0), 1.0);
    vw[0] = a0 * drive[2];
    vw[1] = a1 * drive[3];
    g_v = vw[0];
    g_omega = vw[1];
    if (drive[5] == 0.0) {
        rb_vect zero = {0.0, 0.0};
        rb_velocity(rover, zero, 1.0, h);
    }
}

/* One rover's control step (set-point, substeps, obstacles, pose, boxes): the body of rb_physics,
 * with this rover's obstacles at obst/bodies/clocks/boxes (nobst of them). */
static void physics_one(void *space, void *shape, void *rover, double *vw, const double hi, int64_t substeps,
                        double *time, int64_t nobst, const double *obst, const uint64_t *bodies, double *clocks,
                        double standoff, double *pose, double *boxes, const double *act, const double *drive) {
    if (drive[0] != 0.0) {
        set_point(rover, act, drive, vw, hi);
    }
    g_v = vw[0];
    g_omega = vw[1];
    rb_vect start = p_get_position(rover);
    pose[0] = start.x;
    pose[1] = start.y;
    for (int64_t k = 0; k < substeps; k++) {
        if (nobst > 0) {
            rb_bb bb = p_shape_bb(shape);
            for (int64_t j = 0; j < nobst; j++) {
                const double *o = obst + RB_OBSTACLE_DOUBLES * j;
                void *body = (void *)(uintptr_t)bodies[j];
                double t0 = clocks[j];
                double t1 = t0 + hi;
                double s1[4], s0[4];
                obstacle_state(o, t1, s1);
                double half_w = o[1] + standoff;
                double half_h = o[2] + standoff;
                if (bb.l < s1[0] + half_w && bb.r > s1[0] - half_w && bb.b < s1[1] + half_h &&
                    bb.t > s1[1] - half_h) {
                    rb_vect zero = {0.0, 0.0};
                    p_set_velocity(body, zero);
                    continue;
                }
                obstacle_state(o, t0, s0);
                rb_vect pos = {s0[0], s0[1]};
                rb_vect vel = {s1[2], s1[3]};
                p_set_position(body, pos);
                p_set_velocity(body, vel);
                clocks[j] = t1;
            }
        }
        p_space_step(space, hi);
        *time += hi;
    }
    rb_vect end = p_get_position(rover);
    pose[2] = end.x;
    pose[3] = end.y;
    pose[4] = p_get_angle(rover);
    for (int64_t j = 0; j < nobst; j++) {
        rb_vect p = p_get_position((void *)(uintptr_t)bodies[j]);
        boxes[4 * j] = p.x;
        boxes[4 * j + 1] = p.y;
        boxes[4 * j + 2] = obst[RB_OBSTACLE_DOUBLES * j + 1];
        boxes[4 * j + 3] = obst[RB_OBSTACLE_DOUBLES * j + 2];
    }
}

void rb_physics(int64_t count, const uint64_t *spaces, const uint64_t *shapes, const uint64_t *rovers,
                double *vw, const double *h, const int64_t *substeps, double *time, const int64_t *first,
                const double *obst, const uint64_t *bodies, double *clocks, double standoff, double *pose,
                double *boxes, const double *act, const double *drive) {
    for (int64_t i = 0; i < count; i++) {
        int64_t f = first[i];
        physics_one((void *)(uintptr_t)spaces[i], (void *)(uintptr_t)shapes[i], (void *)(uintptr_t)rovers[i],
                    vw + 2 * i, h[i], substeps[i], time + i, first[i + 1] - f, obst + RB_OBSTACLE_DOUBLES * f,
                    bodies + f, clocks + f, standoff, pose + 5 * i, boxes + 4 * f, act + 2 * i, drive + 6 * i);
    }
}

typedef void (*rb_set_func_fn)(void *body, void *func);

/* cpBodySetVelocityUpdateFunc(bodies[i], func) for every body (set_func: its address): the
 * rovers get rb_velocity for the engine's step and pymunk's Python trampoline back after it. */
void rb_set_velocity_funcs(uint64_t set_func, int64_t count, const uint64_t *bodies, uint64_t func) {
    rb_set_func_fn set = (rb_set_func_fn)(uintptr_t)set_func;
    for (int64_t i = 0; i < count; i++) {
        set((void *)(uintptr_t)bodies[i], (void *)(uintptr_t)func);
    }
}

/* rl_scan on `count` argument blocks `stride` bytes apart; status[i] is scan i's return code. */
void rb_scan_batch(const char *args, int64_t count, int64_t stride, int32_t *status) {
    for (int64_t i = 0; i < count; i++) {
        status[i] = rl_scan((const rl_args *)(const void *)(args + i * stride));
    }
}

/* For the build check: the struct layout the Python side packs (that of lidar_kernel.c). */
int64_t rb_args_size(void) { return (int64_t)sizeof(rl_args); }

int64_t rb_obs_args_size(void);

/* ---- indoor observation (SensorSuite.observe, beacons mode) --------------------------------- */

/* Per rover (8-byte fields; must match _OBS_ARGS in sim/batch.py). */
typedef struct {
    double x, y, theta;
    uint64_t raw;      /* const double[rays]: this step's scan (rb_scan_batch) */
    int64_t rays;
    int64_t sectors;   /* 0: one input per ray */
    uint64_t order;    /* const int64_t[rays] (sector_index) */
    uint64_t bounds;   /* const int64_t[sectors] */
    double range_m;
    int64_t proximity; /* 1: inputs read 1 - d/R */
    uint64_t targets;  /* const double[nt][4]: x0, y0, x1, y1 */
    int64_t nt;
    uint64_t visited;  /* const uint8_t[nt]: before this step's visits */
    uint64_t hazards;  /* const double[nh][4] */
    int64_t nh;
    int64_t pooled;    /* one beacon pair for all targets */
    uint64_t out;      /* double[k + 3 + width] */
    uint64_t after;    /* uint8_t[nt]: the visited flags after this step's visits (for the check) */
    int64_t goal_width; /* beacon inputs: 2 pooled, else 2 * nt (indoor) or 2 * num_targets (field) */
    int64_t field;     /* 1: FieldEnv._observe's layout (tilt inputs, hazard left to Python) */
    int64_t tilt;      /* field: the layout has the tilt inputs */
    uint64_t hills;    /* const double[nhills][4]: Terrain._hills (cx, cy, inv2s2, k) */
    int64_t nhills;    /* -1: no terrain (tilt reads atan(0)) */
    double tilt_scale; /* TILT_FULL_SCALE_RAD */
    /* field: ground_traction at the pose (sim/envs/field.py) into *traction */
    uint64_t surfaces; /* const double[nsurf][5]: x0, y0, x1, y1, traction */
    int64_t nsurf;
    double base_traction;
    double uphill, downhill, cross, min_traction; /* features.UPHILL_LOSS, ... MIN_TRACTION */
    uint64_t traction; /* double[1] */
} rb_obs_args;

static double (*volatile p_exp)(double) = exp;
static double (*volatile p_atan)(double) = atan;


static double (*volatile p_hypot)(double, double) = hypot;

/* The observation SensorSuite.observe returns for an indoor beacons layout, operation for
 * operation: LIDAR (sector minimum in numpy's order and NaN semantics, then d / R, or 1 - d / R),
 * math.sin / math.cos of the heading, the beacons (sim.sensors.beacons, pooled or per target) with
 * the visited flags after this step's visits, the hazard level (hazard_level: Rect.distance is
 * np.hypot, i.e. libm's hypot). The caller checks pose, rays and visited flags before using it. */
static void observe_one(const rb_obs_args *a, double beacon_radius, double falloff) {
    const double x = a->x, y = a->y, theta = a->theta;
    const double *raw = (const double *)(uintptr_t)a->raw;
    double *out = (double *)(uintptr_t)a->out;
    int64_t k;
    if (a->sectors > 0) {
        const int64_t *order = (const int64_t *)(uintptr_t)a->order;
        const int64_t *bounds = (const int64_t *)(uintptr_t)a->bounds;
        k = a->sectors;
        for (int64_t s = 0; s < k; s++) {
            int64_t lo = bounds[s], hi = s + 1 < k ? bounds[s + 1] : a->rays;
            double acc = raw[order[lo]];
            for (int64_t j = lo + 1; j < hi; j++) {
                acc = np_min(acc, raw[order[j]]);
            }
            out[s] = acc;
        }
    } else {
        k = a->rays;
    }
    {
        /* the encoding d / R (or 1 - d / R), from the sector minima in out or the rays in raw */
        const double range_m = a->range_m;
        const double *src = a->sectors > 0 ? out : raw;
        int64_t j = 0;
#ifdef __SSE2__
        /* two lanes at a time: SSE2's divpd / subpd are IEEE double operations per lane (the same
         * bits as the scalar loop below; no FMA exists in SSE2) */
        const __m128d rr = _mm_set1_pd(range_m), one = _mm_set1_pd(1.0);
        for (; j + 2 <= k; j += 2) {
            __m128d v = _mm_div_pd(_mm_loadu_pd(src + j), rr);
            if (a->proximity) {
                v = _mm_sub_pd(one, v);
            }
            _mm_storeu_pd(out + j, v);
        }
#endif
        for (; j < k; j++) {
            out[j] = src[j] / range_m;
            if (a->proximity) {
                out[j] = 1.0 - out[j];
            }
        }
    }
    out[k] = p_sin(theta);
    out[k + 1] = p_cos(theta);
    const double *tg = (const double *)(uintptr_t)a->targets;
    const uint8_t *visited = (const uint8_t *)(uintptr_t)a->visited;
    double *goal = out + k + 2;
    int64_t width = a->goal_width;
    for (int64_t j = 0; j < width; j++) {
        goal[j] = 0.0;
    }
    double c = 0.0, s = 0.0, r2 = beacon_radius * beacon_radius;
    int trig = 0;
    uint8_t *after = (uint8_t *)(uintptr_t)a->after;
    for (int64_t i = 0; i < a->nt; i++) {
        const double *z = tg + 4 * i;
        /* visited after this step: before, or the pose inside the zone (Rect.contains) */
        after[i] = visited[i] || (z[0] <= x && x <= z[2] && z[1] <= y && y <= z[3]);
        if (after[i]) {
            continue;
        }
        double dx = py_min(py_max(x, z[0]), z[2]) - x;
        double dy = py_min(py_max(y, z[1]), z[3]) - y;
        if (dx * dx + dy * dy > r2) {
            continue;
        }
        if (!trig) {
            c = p_cos(theta);
            s = p_sin(theta);
            trig = 1;
        }
        double lateral = -s * dx + c * dy;
        int64_t slot = a->pooled ? 0 : 2 * i;
        if (lateral >= 0.0) {
            goal[slot] = 1.0;
        }
        if (lateral <= 0.0) {
            goal[slot + 1] = 1.0;
        }
    }
    if (a->field) {
        double *rest = goal + width;
        /* Terrain.slopes (gradient: hill by hill, math.exp, in order): for the tilt inputs and
         * the traction (the reference computes them twice at the same pose: the same bits) */
        double along = 0.0, across = 0.0;
        if (a->nhills >= 0) {
            const double *hl = (const double *)(uintptr_t)a->hills;
            double gx = 0.0, gy = 0.0;
            for (int64_t i = 0; i < a->nhills; i++) {
                double dx = x - hl[4 * i];
                double dy = y - hl[4 * i + 1];
                double w = hl[4 * i + 3] * p_exp(-(dx * dx + dy * dy) * hl[4 * i + 2]);
                gx += w * dx;
                gy += w * dy;
            }
            double tc = p_cos(theta), ts = p_sin(theta);
            along = tc * gx + ts * gy;
            across = -ts * gx + tc * gy;
        }
        /* ground_traction: the last surface patch containing the pose, times slope_traction */
        double factor = a->base_traction;
        const double *sf = (const double *)(uintptr_t)a->surfaces;
        for (int64_t i = 0; i < a->nsurf; i++) {
            const double *z = sf + 5 * i;
            if (z[0] <= x && x <= z[2] && z[1] <= y && y <= z[3]) {
                factor = z[4];
            }
        }
        if (a->nhills >= 0) {
            double loss = a->uphill * py_max(along, 0.0) + a->downhill * py_max(-along, 0.0) + a->cross * fabs(across);
            factor *= py_max(a->min_traction, 1.0 - loss);
        }
        *(double *)(uintptr_t)a->traction = factor;
        if (a->tilt) {
            double pitch = p_atan(along) / a->tilt_scale;
            double roll = p_atan(across) / a->tilt_scale;
            *rest++ = py_min(py_max(pitch, -1.0), 1.0);
            *rest++ = py_min(py_max(roll, -1.0), 1.0);
        }
        *rest = 0.0; /* the hazard reading: FieldEnv.hazard_reading, in Python (plumes use math.hypot) */
        return;
    }
    const double *hz = (const double *)(uintptr_t)a->hazards;
    double level = 0.0;
    for (int64_t i = 0; i < a->nh; i++) {
        const double *z = hz + 4 * i;
        double dx = py_max(py_max(z[0] - x, 0.0), x - z[2]);
        double dy = py_max(py_max(z[1] - y, 0.0), y - z[3]);
        level = py_max(level, 1.0 - p_hypot(dx, dy) / falloff);
    }
    out[k + 2 + width] = py_max(0.0, py_min(1.0, level));
}

void rb_observe_batch(const char *args, int64_t count, int64_t stride, double beacon_radius, double falloff) {
    for (int64_t q = 0; q < count; q++) {
        observe_one((const rb_obs_args *)(const void *)(args + q * stride), beacon_radius, falloff);
    }
}

int64_t rb_obs_args_size(void) { return (int64_t)sizeof(rb_obs_args); }

/* Optional phase timers of rb_lean_finish (bench/bench_batch.py --breakdown): seconds spent in
 * the scans, the observations and the bookkeeping while g_profile is set. */
#include <time.h>
static int g_profile = 0;
static double g_phase[3];
static double g_count[4]; /* rb_scan_pruned: segments windowed, ray tests, tests skipped, divisions */

static double now_s(void) { /* this thread's CPU time: other processes' load does not count */
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Turn the timers on (1) or off (0); out (7 doubles, may be NULL) receives and resets them and
 * the scan counters. */
void rb_lean_profile(int64_t on, double *out) {
    g_profile = (int)on;
    if (out != NULL) {
        out[0] = g_phase[0], out[1] = g_phase[1], out[2] = g_phase[2];
        out[3] = g_count[0], out[4] = g_count[1], out[5] = g_count[2], out[6] = g_count[3];
    }
    g_phase[0] = g_phase[1] = g_phase[2] = 0.0;
    g_count[0] = g_count[1] = g_count[2] = g_count[3] = 0.0;
}

/* ---- rl_scan with occlusion pruning (lean mode) -----------------------------------------------
 *
 * rb_scan_pruned returns rl_scan's bits with fewer divisions. rl_scan tests every ray of a
 * segment's window (two divisions a test) and keeps per ray the minimum of the hit ranges (in
 * three slots for the wrapped windows, merged at the end). Here the same segments, windows and
 * per-ray operations (ray_hit's den, tt, num, uu, the same hit rule), but:
 *  - the hit rule decided by comparisons where they settle it (see the loop), dividing only for
 *    the range of a hit;
 *  - one minimum per ray instead of three slots: the hits are never NaN (tt >= 0 fails for NaN)
 *    and a minimum of non-NaN doubles is one of them whatever the order, except for the sign of a
 *    zero tie; a range of exactly 0 needs a = 0 x e, so a segment with |a x e| that small sends
 *    the whole scan to rl_scan;
 *  - segments roughly in order of their distance from the rover (nearest first, 32 buckets), and a ray's test is
 *    skipped when no hit of this segment can be below the ray's best range so far: with lb a
 *    lower bound of every hit range of the segment, lb > best means min(best, tt) == best.
 *    lb = d * (1 - 1e-7) - 1e-9 * (1 + |a|_1 + |e|_1), d the computed distance from the rover to
 *    the segment, is such a bound for segments with |a x e| >= 1e-3 |a|_1 |e|_1 (else lb = -inf):
 *    where den does not cancel (|den| > 2^-20 (|dx ey| + |dy ex|)) a x e and den are within 1e-9
 *    relative of their exact values, so a computed hit (0 <= uu <= 1, tt >= 0) is the exact
 *    intersection of the ray with the segment's line within 1e-9 relative, at a point within
 *    1e-12 relative of the segment, hence at least d (1 - 1e-9) away; where den cancels,
 *    |tt| >= 2^20 |a x e| / |e|_1 >= 1000 |a|_1 > d. A segment with lb > range_m changes no ray
 *    and is dropped before its window (its coordinates are finite: rl_scan's window is valid).
 * Dense mode (a few needed rays) is rl_scan itself. */
int rb_scan_pruned(const rl_args *a) {
    const int mode = (int)((a->flags >> 1) & 3);
    const int64_t n = a->rays;
    const int64_t nblock = a->nblock, ndyn = a->ndyn, nbox = a->nbox;
    const int64_t total = nblock + ndyn + 4 * nbox;
    if (mode == MODE_DENSE || total == 0) {
        return rl_scan(a);
    }
    const double nd = (double)n;
    const int cull = (int)(a->flags & 1);
    const double *block = (const double *)(uintptr_t)a->block;
    const double *dyn = (const double *)(uintptr_t)a->dyn;
    const double *boxes = (const double *)(uintptr_t)a->boxes;
    const double *cos_t = (const double *)(uintptr_t)a->cos_t;
    const double *sin_t = (const double *)(uintptr_t)a->sin_t;
    const double range_m = a->range_m;
    double *out = (double *)(uintptr_t)a->out;
    int64_t i, j, m = 0;
    /* rows ax, ay, ex, ey, a x e, k0, lb of the segments kept, their window counts, bucket, order */
    enum { NB = 32 };
    double *F = (double *)malloc((size_t)(7 * total) * sizeof(double) + (size_t)(3 * total) * sizeof(int64_t));
    if (F == NULL) {
        return RL_NO_MEMORY;
    }
    double *Fax = F, *Fay = F + total, *Fex = F + 2 * total, *Fey = F + 3 * total;
    double *Faxe = F + 4 * total, *Fk0 = F + 5 * total, *Flb = F + 6 * total;
    int64_t *Fcount = (int64_t *)(void *)(F + 7 * total), *Fbucket = Fcount + total, *order = Fbucket + total;
    int64_t filled[NB + 1] = {0};

    for (j = 0; j < total; j++) {
        double f[6];
        if (!rl_frame_segment(a, j, nblock, ndyn, block, dyn, boxes, cull, f)) {
            continue;
        }
        double ax = f[0], ay = f[1], bx = f[2], by = f[3], ex = f[4], ey = f[5];
        double axe = ax * ey - ay * ex;
        double l1a = fabs(ax) + fabs(ay), l1e = fabs(ex) + fabs(ey);
        if (!(fabs(axe) > 1e-150)) {
            free(F);
            return rl_scan(a); /* (a range of 0, or NaN: the reference's own code) */
        }
        double lb = -INFINITY;
        double ee = ex * ex + ey * ey;
        if (fabs(axe) >= 1e-3 * l1a * l1e && ee > 0.0 && isfinite(ee) && isfinite(l1a)) {
            double tc = -(ax * ex + ay * ey) / ee;
            tc = tc < 0.0 ? 0.0 : (tc > 1.0 ? 1.0 : tc);
            double cx = ax + tc * ex, cy = ay + tc * ey;
            lb = sqrt(cx * cx + cy * cy) * (1.0 - 1e-7) - 1e-9 * (1.0 + l1a + l1e);
            if (lb > range_m) {
                continue; /* beyond every ray's range: no test can change a ray (finite: a valid window) */
            }
        }
        double k0;
        int64_t count;
        if (!window(atan2(ay, ax) * a->inv_step, atan2(by, bx) * a->inv_step, nd, &k0, &count)) {
            free(F);
            return RL_BAD_WINDOW;
        }
        Fax[m] = ax;
        Fay[m] = ay;
        Fex[m] = ex;
        Fey[m] = ey;
        Faxe[m] = axe;
        Fk0[m] = k0;
        Fcount[m] = count;
        Flb[m] = lb;
        int64_t bucket = lb > 0.0 ? (int64_t)(lb / range_m * (NB - 1)) : 0;
        Fbucket[m] = bucket;
        filled[bucket + 1] += 1;
        m++;
    }
    for (int q = 0; q < NB; q++) { /* nearest first: counting sort by distance bucket */
        filled[q + 1] += filled[q];
    }
    for (j = 0; j < m; j++) {
        order[filled[Fbucket[j]]++] = j;
    }

    const uint8_t *mask = mode == MODE_MASKED ? (const uint8_t *)(uintptr_t)a->mask : NULL;
    for (i = 0; i < n; i++) {
        out[i] = range_m;
    }
    for (int64_t q = 0; q < m; q++) {
        j = order[q];
        const double ax = Fax[j], ay = Fay[j], ex = Fex[j], ey = Fey[j], axe = Faxe[j], lb = Flb[j];
        int64_t tests = 0, skipped = 0, divs = 0;
        /* the window's rays r3 = k0 + n .. k0 + n + count - 1 (those in [0, 3n)), as runs of
         * consecutive rays r = r3 mod n */
        int64_t lo3 = (int64_t)(Fk0[j] + nd), hi3 = lo3 + Fcount[j];
        lo3 = lo3 < 0 ? 0 : lo3;
        hi3 = hi3 > 3 * n ? 3 * n : hi3;
        for (int64_t r3 = lo3; r3 < hi3;) {
            int64_t base = r3 >= 2 * n ? 2 * n : (r3 >= n ? n : 0);
            int64_t stop = hi3 < base + n ? hi3 : base + n;
            int64_t r = r3 - base, rend = stop - base;
            r3 = stop;
#ifdef __SSE2__
            /* two rays at a time, the reference's own expressions (den, tt, num, uu, the hit
             * rule, numpy's minimum): SSE2's mulpd/subpd/divpd/cmppd are IEEE per lane. A lane
             * the bound prunes is computed anyway (it cannot change the ray: the same result);
             * rays the mask leaves out are never written. */
            const __m128d vax = _mm_set1_pd(ax), vay = _mm_set1_pd(ay), vex = _mm_set1_pd(ex), vey = _mm_set1_pd(ey);
            const __m128d vaxe = _mm_set1_pd(axe), vlb = _mm_set1_pd(lb), zero = _mm_setzero_pd(), one = _mm_set1_pd(1.0);
            for (; r + 2 <= rend; r += 2) {
                __m128d best = _mm_loadu_pd(out + r);
                int need = mask == NULL ? 3 : ((mask[r] ? 1 : 0) | (mask[r + 1] ? 2 : 0));
                int live = need & ~_mm_movemask_pd(_mm_cmpgt_pd(vlb, best));
                tests += 2;
                if (!live) {
                    skipped += 2;
                    continue;
                }
                divs += 4;
                __m128d dx = _mm_loadu_pd(cos_t + r), dy = _mm_loadu_pd(sin_t + r);
                __m128d den = _mm_sub_pd(_mm_mul_pd(dx, vey), _mm_mul_pd(dy, vex));
                __m128d tt = _mm_div_pd(vaxe, den);
                __m128d num = _mm_sub_pd(_mm_mul_pd(vax, dy), _mm_mul_pd(vay, dx));
                __m128d uu = _mm_div_pd(num, den);
                __m128d hit = _mm_and_pd(_mm_and_pd(_mm_cmpge_pd(uu, zero), _mm_cmple_pd(uu, one)), _mm_cmpge_pd(tt, zero));
                if (need != 3) {
                    hit = _mm_and_pd(hit, _mm_castsi128_pd(_mm_set_epi64x(need & 2 ? -1 : 0, need & 1 ? -1 : 0)));
                }
                /* np_min(best, tt) = best < tt ? best : tt (best is never NaN) */
                __m128d keep = _mm_cmplt_pd(best, tt);
                __m128d low = _mm_or_pd(_mm_and_pd(keep, best), _mm_andnot_pd(keep, tt));
                _mm_storeu_pd(out + r, _mm_or_pd(_mm_and_pd(hit, low), _mm_andnot_pd(hit, best)));
            }
#endif
            for (; r < rend; r++) {
                tests++;
                if (lb > out[r] || (mask != NULL && !mask[r])) {
                    skipped++;
                    continue; /* no hit of this segment can be below the ray's best */
                }
                const double dx = cos_t[r], dy = sin_t[r];
                double den = dx * ey;
                den -= dy * ex;
                double num = ax * dy;
                num -= ay * dx;
                /* the hit rule (uu >= 0, uu <= 1, tt >= 0) without dividing where it is settled:
                 * num / den == (-num) / (-den) exactly, so with dp = |den| in [2^-900, 1e10] and
                 * |a x e| > 1e-150 (no underflow to a signed zero): tt >= 0 iff ap >= 0, uu >= 0 iff
                 * np >= 0 (np <= -1e-250), uu <= 1 iff np <= dp (1 - 2^-50), not if np >= dp (1 + 2^-50) */
                int hit = -1;
                double dp = den, np = num, ap = axe;
                if (den < 0.0) {
                    dp = -den, np = -num, ap = -axe;
                }
                if (dp > 0x1p-900 && dp < 1e10) {
                    if (ap < 0.0 || np <= -1e-250) {
                        hit = 0;
                    } else if (np >= 0.0) {
                        if (np <= dp * (1.0 - 0x1p-50)) {
                            hit = 1;
                        } else if (np >= dp * (1.0 + 0x1p-50)) {
                            hit = 0;
                        }
                    }
                }
                if (hit == 1) {
                    divs++;
                    out[r] = np_min(out[r], axe / den);
                } else if (hit < 0) { /* the reference's operations */
                    divs += 2;
                    double tt = axe / den;
                    double uu = num / den;
                    if (uu >= 0.0 && uu <= 1.0 && tt >= 0.0) {
                        out[r] = np_min(out[r], tt);
                    }
                }
            }
        }
        if (g_profile) {
            g_count[1] += (double)tests, g_count[2] += (double)skipped, g_count[3] += (double)divs;
        }
    }
    if (g_profile) {
        g_count[0] += (double)m;
    }
    free(F);
    return 0;
}

static int g_scan_pruned = 1;

/* Which scan lean mode runs: 1 rb_scan_pruned, 0 rl_scan (the same bits; for benchmarks). */
void rb_set_scan_pruned(int64_t on) { g_scan_pruned = (int)on; }

/* rb_scan_pruned on `count` argument blocks (as rb_scan_batch), for the tests. */
void rb_scan_batch_pruned(const char *args, int64_t count, int64_t stride, int32_t *status) {
    for (int64_t i = 0; i < count; i++) {
        status[i] = rb_scan_pruned((const rl_args *)(const void *)(args + i * stride));
    }
}

/* ---- lean mode: a whole control step of many rovers, bookkeeping included --------------------
 *
 * Why: in the engine's ordinary step every rover's bookkeeping (targets, cells, hazards,
 * stagnation, fitness, info) is its env's Python, about half of a rover-step, and the arguments of
 * the kernels are packed per rover per step. In lean mode (BatchEngine.step_lean) the episode state
 * of each rover lives in one rb_lean block, written once per episode by sim/batch.py; a step is
 * rb_lean_physics (set-point, substeps, obstacles; the displacement and the plume offsets whose
 * lengths need CPython's math.hypot, which stays Python), then rb_lean_finish (grid cell, rl_scan,
 * the observation, then FieldEnv/RoverIndoorEnv._after_physics and EpisodeStateMixin._finish_step
 * ported operation for operation). sim/batch.py writes the state back into the env objects at an
 * episode's end (or on request) and builds the info with the env's own _info.
 * Every block field is 8 bytes: the ctypes mirror in sim/batch.py has the same layout. */

typedef struct {
    /* physics (per episode; time, clocks, drive[4] (traction), drive[5] (touching), vw, pose per step) */
    uint64_t space, shape, body;
    double h;
    int64_t substeps;
    double time;
    int64_t nobst;
    uint64_t obst;   /* const double[nobst][16] */
    uint64_t bodies; /* const uint64_t[nobst] */
    uint64_t clocks; /* double[nobst] */
    uint64_t boxes;  /* double[nobst][4] */
    double drive[6];
    double vw[2];
    double pose[5];
    /* LIDAR grid (LidarGrid.native_block): table int64[nx * ny][3] of (block, columns, everything) */
    uint64_t grid;
    double gx0, gy0, gcell;
    int64_t gnx, gny;
    uint64_t every_block;
    int64_t every_cols;
    int64_t scan_mode; /* the ray mode bits of rl_args.flags (mode << 1) */
    rl_args scan;      /* per episode: mask .. inv_step and out; per step: pose, block, boxes, flags */
    rb_obs_args obs;   /* per episode: all but x, y, theta (raw: scan.out) */
    /* the hypot hand-over: hq[0..1] displacement, then (dx, dy) per plume; hr the lengths */
    uint64_t hq, hr;
    /* bookkeeping */
    int64_t field;         /* 0: RoverIndoorEnv, 1: FieldEnv */
    int64_t success_rule;  /* 0 indoor, 1 field: returned, 2 field: visited >= success_count */
    int64_t need_return;   /* FieldEnv.targets_for_return */
    int64_t success_count;
    double start_zone[4];
    uint64_t visited; /* uint8[nt] (the env's own bool array) */
    int64_t nt;
    uint64_t targets; /* const double[nt][4] */
    uint64_t hazards; /* const double[nh][4] */
    int64_t nh;
    uint64_t in_hazard; /* uint8[nh] */
    int64_t nplumes;
    uint64_t plumes;    /* const double[np][8]: origin x, y, direction x, y, speed, length, radius, phase_m */
    uint64_t in_plume;  /* uint8[np] */
    uint64_t cells;     /* uint8[rows * cols] (the env's own bool array) */
    uint64_t reachable; /* const uint8[rows * cols] */
    int64_t rows, cols;
    double cell_size;
    int64_t explored;
    int64_t steps;
    double control_dt, max_time_s;
    int64_t charge_early_end;
    int64_t collisions, success, returned;
    int64_t window;
    double min_disp;
    uint64_t hist; /* double[window + 1][2]: the stagnation window, a ring */
    int64_t hist_len, hist_head;
    int64_t since_goal;
    double c[8]; /* goal, return_bonus, exploration_per_cell, time_per_s, distance_per_m, collision, hazard_entry, stagnation */
    int64_t cap, cells_rewarded;
    double totals[8], terms[8];
    int64_t impacts, severe; /* this step's collision events (from the Python monitor) */
    double reward;
    int64_t terminated, truncated, stuck;
    uint64_t after; /* uint8[nt] scratch of the observation */
    uint64_t trail; /* double[trail_cap][2]: the poses env.trail gets at the next write-back */
    int64_t trail_cap, trail_len;
    int64_t nvisited; /* targets visited after this step (info["targets_visited"]) */
    /* goal-progress shaping, the goal vector and the on-board inputs. Each needs lengths by
     * CPython's math.hypot (its own algorithm, not libm's), so rb_lean_physics leaves their
     * vectors in hq at these slots (-1: the rover has none) and rb_lean_finish reads hr. */
    int64_t gp_slot;     /* goal distance, visited flags before (gp_slot) / after (gp_slot + 1) the step */
    double gp;           /* goal_progress: reward per metre closed on the goal */
    double progress_d;   /* EpisodeStateMixin._progress_d */
    double start_xy[2];  /* world.start: next_goal's goal once every target is visited */
    int64_t gv_slot;     /* goal vector (goal_mode "vector"): (fwd, left) before the cap, and its norm */
    double gv_scale;     /* GOAL_VECTOR_SCALE_M */
    int64_t ob_offset;   /* index of the first on-board input in the observation (-1: none) */
    int64_t hv_slot;     /* home vector (DeadReckoning.home_vector) */
    double hv_scale;     /* HOME_VECTOR_SCALE_M */
    double odo[7];       /* DeadReckoning: gain, drift, px, py, bias, last x, last y */
    int64_t ob_clock, ob_left;
    int64_t need_left;   /* targets_for_return, for the targets_left input */
    int64_t indoor_tilt; /* RoverIndoorEnv with a tilt layout: two zero inputs before hazard */
} rb_lean;

int64_t rb_lean_size(void) { return (int64_t)sizeof(rb_lean); }

/* Offsets of a few fields, for the layout check of the ctypes mirror. */
void rb_lean_offsets(int64_t *out) {
    out[0] = (int64_t)offsetof(rb_lean, scan);
    out[1] = (int64_t)offsetof(rb_lean, obs);
    out[2] = (int64_t)offsetof(rb_lean, hq);
    out[3] = (int64_t)offsetof(rb_lean, totals);
    out[4] = (int64_t)offsetof(rb_lean, after);
}

static uint64_t p_set_func, p_rover_velocity, p_python_velocity;

#define RB_CELL_MISSING 1 /* rb_lean_finish: the rover's LIDAR grid cell is not built yet */

/* cpBodySetVelocityUpdateFunc and the two velocity functions: rb_velocity for the engine's
 * substeps, pymunk's Python trampoline back after each rover's step (env.step works as before). */
void rb_init_lean(uint64_t set_func, uint64_t python_velocity) {
    p_set_func = set_func;
    p_rover_velocity = (uint64_t)(uintptr_t)&rb_velocity;
    p_python_velocity = python_velocity;
}

static double (*volatile p_pow)(double, double) = pow;



/* Python's float ** 2 (float_pow: 0 and 1 handled first, the sign dropped, then libm's pow). */
static double py_square(double v) {
    if (v != v) {
        return v;
    }
    if (v == 0.0) {
        return 0.0;
    }
    double a = fabs(v);
    if (a == 1.0) {
        return 1.0;
    }
    return p_pow(a, 2.0);
}

/* Python's float // (float_floor_div, _float_div_mod). */
static double py_floordiv(double vx, double wx) {
    double mod = fmod(vx, wx);
    double div = (vx - mod) / wx;
    if (mod) {
        if ((wx < 0) != (mod < 0)) {
            div -= 1.0;
        }
    }
    double floordiv;
    if (div) {
        floordiv = floor(div);
        if (div - floordiv > 0.5) {
            floordiv += 1.0;
        }
    } else {
        floordiv = copysign(0.0, vx / wx);
    }
    return floordiv;
}

/* min(max(int(v // size), 0), n - 1) of World.cell_of (v finite). */
static int64_t cell_index(double v, double size, int64_t n) {
    double f = py_floordiv(v, size);
    if (f < 0.0) {
        return 0;
    }
    if (f > (double)(n - 1)) {
        return n - 1;
    }
    return (int64_t)f;
}

static int rect_contains(const double *z, double x, double y) {
    return z[0] <= x && x <= z[2] && z[1] <= y && y <= z[3];
}

/* sim.sensors.next_goal: the centre of the nearest unvisited target (d2 by Python's float ** 2,
 * the first of equals), else the start. `after`: the flags after this step's visits at (x, y)
 * (Rect.contains), which rb_lean_finish then sets by the same test. */
static void next_goal(const rb_lean *r, double x, double y, int after, double *gx, double *gy) {
    const double *tg = (const double *)(uintptr_t)r->targets;
    const uint8_t *visited = (const uint8_t *)(uintptr_t)r->visited;
    int found = 0;
    double best = INFINITY, bx = 0.0, by = 0.0;
    for (int64_t i = 0; i < r->nt; i++) {
        const double *z = tg + 4 * i;
        if (visited[i] || (after && rect_contains(z, x, y))) {
            continue;
        }
        double cx = 0.5 * (z[0] + z[2]), cy = 0.5 * (z[1] + z[3]);
        double d2 = py_square(cx - x) + py_square(cy - y);
        if (d2 < best) {
            found = 1;
            best = d2;
            bx = cx;
            by = cy;
        }
    }
    if (!found) {
        bx = r->start_xy[0];
        by = r->start_xy[1];
    }
    *gx = bx;
    *gy = by;
}

/* sim.sensors.goal_vector up to its norm: the rover-frame (forward, left) over `scale`. */
static void goal_frame(double dx, double dy, double theta, double scale, double *out) {
    double c = p_cos(theta), s = p_sin(theta);
    out[0] = (c * dx + s * dy) / scale;
    out[1] = (-s * dx + c * dy) / scale;
}

/* goal_vector's cap: (fwd, left) / norm where the norm (math.hypot, from Python) exceeds 1. */
static void goal_cap(const double *v, double norm, double *out) {
    double fwd = v[0], left = v[1];
    if (norm > 1.0) {
        fwd = fwd / norm;
        left = left / norm;
    }
    out[0] = fwd;
    out[1] = left;
}

/* Phase 1 of a lean step for rovers index[0..count-1] of the blocks at `state`: the set-point from
 * act[2b..2b+1] (touching[i]: the monitor's count), the substeps with the obstacles, then the hypot
 * requests: the displacement, and per plume (x - cx, y - cy) at the step's sim time. */
void rb_lean_physics(char *state, const int64_t *index, int64_t count, const double *act,
                     const int64_t *touching, double standoff) {
    rb_set_func_fn set = (rb_set_func_fn)(uintptr_t)p_set_func;
    for (int64_t i = 0; i < count; i++) {
        rb_lean *r = (rb_lean *)(void *)(state + index[i] * (int64_t)sizeof(rb_lean));
        void *body = (void *)(uintptr_t)r->body;
        r->drive[5] = (double)touching[i];
        set(body, (void *)(uintptr_t)p_rover_velocity);
        physics_one((void *)(uintptr_t)r->space, (void *)(uintptr_t)r->shape, body, r->vw, r->h, r->substeps,
                    &r->time, r->nobst, (const double *)(uintptr_t)r->obst, (const uint64_t *)(uintptr_t)r->bodies,
                    (double *)(uintptr_t)r->clocks, standoff, r->pose, (double *)(uintptr_t)r->boxes,
                    act + 2 * index[i], r->drive);
        set(body, (void *)(uintptr_t)p_python_velocity);
        double *hq = (double *)(uintptr_t)r->hq;
        const double x = r->pose[2], y = r->pose[3];
        hq[0] = x - r->pose[0];
        hq[1] = y - r->pose[1];
        if (r->nplumes > 0) {
            double t = (double)(r->steps + 1) * r->control_dt; /* sim_time after this step */
            const double *pl = (const double *)(uintptr_t)r->plumes;
            for (int64_t k = 0; k < r->nplumes; k++) {
                const double *p = pl + 8 * k;
                /* Plume.centre: s = (phase_m + speed * t) % length, origin + direction * s */
                double s = py_mod(p[7] + p[4] * t, p[5]);
                double cx = p[0] + p[2] * s, cy = p[1] + p[3] * s;
                hq[2 + 2 * k] = x - cx;
                hq[3 + 2 * k] = y - cy;
            }
        }
        if (r->gp_slot >= 0 || r->gv_slot >= 0) {
            double ax, ay; /* the goal of the observation: the flags after this step's visits */
            next_goal(r, x, y, 1, &ax, &ay);
            if (r->gp_slot >= 0) { /* _goal_distance before (the step's goal) and after the visits */
                double bx, by;
                next_goal(r, x, y, 0, &bx, &by);
                hq[2 * r->gp_slot] = bx - x;
                hq[2 * r->gp_slot + 1] = by - y;
                hq[2 * r->gp_slot + 2] = ax - x;
                hq[2 * r->gp_slot + 3] = ay - y;
            }
            if (r->gv_slot >= 0) {
                goal_frame(ax - x, ay - y, r->pose[4], r->gv_scale, hq + 2 * r->gv_slot);
            }
        }
        if (r->hv_slot >= 0) {
            /* OnboardSensorSuite.advance (DeadReckoning.advance at this step's end and sim time),
             * then home_vector: goal_vector(px, py, theta + bias, (0, 0), HOME_VECTOR_SCALE_M) */
            double *od = r->odo;
            double t = (double)(r->steps + 1) * r->control_dt;
            double dx = x - od[5], dy = y - od[6];
            od[5] = x;
            od[6] = y;
            double b = od[1] * t;
            od[4] = b;
            double c = p_cos(b), s = p_sin(b);
            od[2] += od[0] * (c * dx - s * dy);
            od[3] += od[0] * (s * dx + c * dy);
            goal_frame(0.0 - od[2], 0.0 - od[3], r->pose[4] + od[4], r->hv_scale, hq + 2 * r->hv_slot);
        }
    }
}

/* Phase 2 for rovers index[0..count-1]: scan, observation, bookkeeping. hr holds the lengths of
 * phase 1's requests (math.hypot), impacts/severe are set. status[i]: 0 done, RB_CELL_MISSING the
 * grid cell is not built yet (nothing done: sim/batch.py builds it and calls again), else the
 * scan's error code (RL_NO_MEMORY, RL_BAD_WINDOW: negative).
 * rewards[b], terminated_out[b], truncated_out[b]: the step's outputs of rover b = index[i]. */
void rb_lean_finish(char *state, const int64_t *index, int64_t count, int32_t *status, double beacon_radius,
                    double falloff, double *rewards, uint8_t *terminated_out, uint8_t *truncated_out) {
    for (int64_t i = 0; i < count; i++) {
        rb_lean *r = (rb_lean *)(void *)(state + index[i] * (int64_t)sizeof(rb_lean));
        const double x = r->pose[2], y = r->pose[3], theta = r->pose[4];
        /* LidarGrid.native_block */
        const int64_t *cellref;
        uint64_t block;
        int64_t ncols, every;
        double fi = (x - r->gx0) / r->gcell, fj = (y - r->gy0) / r->gcell;
        if (!(0.0 <= fi && fi < (double)r->gnx && 0.0 <= fj && fj < (double)r->gny)) {
            block = r->every_block, ncols = r->every_cols, every = 1;
        } else {
            cellref = (const int64_t *)(uintptr_t)r->grid + 3 * ((int64_t)fj * r->gnx + (int64_t)fi);
            if (cellref[0] == 0) {
                status[i] = RB_CELL_MISSING;
                continue;
            }
            block = (uint64_t)cellref[0], ncols = cellref[1], every = cellref[2];
        }
        rl_args *a = &r->scan;
        a->x = x;
        a->y = y;
        a->c = p_cos(theta);
        a->s = p_sin(theta);
        a->block = block;
        a->nblock = ncols;
        a->dyn = 0;
        a->ndyn = 0;
        a->boxes = r->boxes;
        a->nbox = r->nobst;
        a->flags = ((every || theta != theta) ? 1 : 0) | r->scan_mode;
        double t0 = g_profile ? now_s() : 0.0;
        int code = g_scan_pruned ? rb_scan_pruned(a) : rl_scan(a);
        double t1 = g_profile ? now_s() : 0.0;
        status[i] = code;
        if (code != 0) {
            continue;
        }
        rb_obs_args *o = &r->obs;
        o->x = x;
        o->y = y;
        o->theta = theta;
        o->raw = a->out;
        o->traction = (uint64_t)(uintptr_t)&r->drive[4];
        o->after = r->after;
        observe_one(o, beacon_radius, falloff);
        double t2 = g_profile ? now_s() : 0.0;

        /* _after_physics */
        const double *hr = (const double *)(uintptr_t)r->hr;
        const double *hq = (const double *)(uintptr_t)r->hq;
        double *obs_out = (double *)(uintptr_t)o->out;
        const int64_t obs_k = o->sectors > 0 ? o->sectors : o->rays;
        if (r->gv_slot >= 0) { /* (observe_one left the goal slots at 0: nt is 0 for it) */
            goal_cap(hq + 2 * r->gv_slot, hr[r->gv_slot], obs_out + obs_k + 2);
        }
        if (r->indoor_tilt) { /* RoverIndoorEnv._observe: the flat floor's tilt reads (0, 0), before hazard */
            double *hz_in = obs_out + obs_k + 2 + o->goal_width;
            hz_in[2] = hz_in[0];
            hz_in[0] = 0.0;
            hz_in[1] = 0.0;
        }
        const double travelled = hr[0];
        r->steps += 1;
        if (r->trail_len < r->trail_cap) {
            double *tr = (double *)(uintptr_t)r->trail;
            tr[2 * r->trail_len] = x;
            tr[2 * r->trail_len + 1] = y;
        }
        r->trail_len += 1;
        r->collisions += r->impacts;
        int64_t new_targets = 0, nvisited = 0;
        uint8_t *visited = (uint8_t *)(uintptr_t)r->visited;
        const double *tg = (const double *)(uintptr_t)r->targets;
        for (int64_t k = 0; k < r->nt; k++) {
            if (!visited[k] && rect_contains(tg + 4 * k, x, y)) {
                visited[k] = 1;
                new_targets += 1;
            }
            nvisited += visited[k] ? 1 : 0;
        }
        r->nvisited = nvisited;
        int returned;
        if (!r->field) {
            returned = !r->success && nvisited == r->nt && rect_contains(r->start_zone, x, y);
            r->success = r->success || returned;
        } else {
            returned = !r->returned && nvisited >= r->need_return && rect_contains(r->start_zone, x, y);
            r->returned = r->returned || returned;
            r->success = r->success_rule == 1 ? r->returned : nvisited >= r->success_count;
        }
        /* _visit_cell */
        int64_t new_cells = 0;
        int64_t cell = cell_index(y, r->cell_size, r->rows) * r->cols + cell_index(x, r->cell_size, r->cols);
        uint8_t *cells = (uint8_t *)(uintptr_t)r->cells;
        if (!cells[cell]) {
            cells[cell] = 1;
            r->explored += ((const uint8_t *)(uintptr_t)r->reachable)[cell] ? 1 : 0;
            new_cells = 1;
        }
        /* hazard entries: the zones, then (field) the plumes; and the field's hazard reading */
        int64_t entries = 0;
        uint8_t *in_hazard = (uint8_t *)(uintptr_t)r->in_hazard;
        const double *hz = (const double *)(uintptr_t)r->hazards;
        for (int64_t k = 0; k < r->nh; k++) {
            int inside = rect_contains(hz + 4 * k, x, y);
            entries += (inside && !in_hazard[k]) ? 1 : 0;
            in_hazard[k] = (uint8_t)inside;
        }
        if (r->field) {
            double level = 0.0;
            if (r->nh > 0) { /* hazard_level (Rect.distance: libm's hypot, as np.hypot) */
                for (int64_t k = 0; k < r->nh; k++) {
                    const double *z = hz + 4 * k;
                    double dx = py_max(py_max(z[0] - x, 0.0), x - z[2]);
                    double dy = py_max(py_max(z[1] - y, 0.0), y - z[3]);
                    level = py_max(level, 1.0 - p_hypot(dx, dy) / falloff);
                }
                level = py_max(0.0, py_min(1.0, level));
            }
            if (r->nplumes > 0) {
                uint8_t *in_plume = (uint8_t *)(uintptr_t)r->in_plume;
                const double *pl = (const double *)(uintptr_t)r->plumes;
                double plume = 0.0;
                for (int64_t k = 0; k < r->nplumes; k++) {
                    double d = hr[1 + k] - pl[8 * k + 6]; /* Plume.distance */
                    int inside = d < 0.0;
                    entries += (inside && !in_plume[k]) ? 1 : 0;
                    in_plume[k] = (uint8_t)inside;
                    plume = py_max(plume, 1.0 - d / falloff);
                }
                level = py_max(level, py_max(0.0, py_min(1.0, plume)));
            }
            obs_out[obs_k + 2 + o->goal_width + (o->tilt ? 2 : 0)] = level;
        }
        /* _finish_step: StagnationDetector.update */
        int goal_reached = new_targets > 0 || returned;
        double *hist = (double *)(uintptr_t)r->hist;
        int64_t cap = r->window + 1;
        if (r->hist_len == cap) {
            r->hist_head = (r->hist_head + 1) % cap;
        } else {
            r->hist_len += 1;
        }
        int64_t last = (r->hist_head + r->hist_len - 1) % cap;
        hist[2 * last] = x;
        hist[2 * last + 1] = y;
        r->since_goal = goal_reached ? 0 : r->since_goal + 1;
        int stuck = 0;
        if (!(r->hist_len <= r->window || r->since_goal < r->window)) {
            double x0 = hist[2 * r->hist_head], y0 = hist[2 * r->hist_head + 1];
            stuck = py_square(x - x0) + py_square(y - y0) < py_square(r->min_disp);
        }
        stuck = stuck && !returned;
        /* FitnessAccumulator.step */
        int64_t room = r->cap - r->cells_rewarded;
        room = room > 0 ? room : 0;
        int64_t rewarded = new_cells < room ? new_cells : room;
        r->cells_rewarded += rewarded;
        double *t = r->terms;
        t[0] = r->c[0] * (double)new_targets;
        t[1] = returned ? r->c[1] : 0.0;
        t[2] = r->c[2] * (double)rewarded;
        t[3] = r->c[3] * r->control_dt;
        t[4] = r->c[4] * travelled;
        t[5] = r->c[5] * (double)r->impacts;
        t[6] = r->c[6] * (double)entries;
        t[7] = stuck ? r->c[7] : 0.0;
        for (int k = 0; k < 8; k++) {
            r->totals[k] += t[k];
        }
        int terminated = returned || r->severe || stuck;
        double sim_time = (double)r->steps * r->control_dt;
        if (terminated && !returned && r->charge_early_end) { /* FitnessAccumulator.charge_time */
            double charge = r->c[3] * py_max(0.0, r->max_time_s - sim_time);
            r->totals[3] += charge;
            t[3] += charge;
        }
        if (r->gp_slot >= 0) { /* _add_goal_progress: fitness.add_shaping("goal", ...), then the goal term */
            double d = hr[r->gp_slot];
            double v = r->gp * (r->progress_d - d);
            r->totals[0] += v;
            t[0] += v;
            if (new_targets) {
                d = hr[r->gp_slot + 1]; /* (the goal of the flags after the visits) */
            }
            r->progress_d = d;
        }
        r->truncated = !terminated && sim_time >= r->max_time_s - 1e-9;
        r->terminated = terminated;
        r->stuck = stuck;
        double reward = 0.0 + t[0]; /* float(sum(terms.values())): 0, then the terms in order */
        for (int k = 1; k < 8; k++) {
            reward += t[k];
        }
        r->reward = reward;
        if (r->ob_offset >= 0) { /* EpisodeStateMixin._onboard_inputs, after hazard */
            double *ob = obs_out + r->ob_offset;
            if (r->hv_slot >= 0) {
                goal_cap(hq + 2 * r->hv_slot, hr[r->hv_slot], ob);
                ob += 2;
            }
            if (r->ob_clock) {
                *ob++ = py_min(py_max(sim_time / r->max_time_s, 0.0), 1.0);
            }
            if (r->ob_left) {
                double left = 0.0;
                if (r->need_left) { /* max(0, needed - visited) / needed: int / int, correctly rounded */
                    int64_t m = r->need_left - nvisited;
                    left = (double)(m > 0 ? m : 0) / (double)r->need_left;
                }
                *ob++ = py_min(py_max(left, 0.0), 1.0);
            }
        }
        rewards[index[i]] = reward; /* (the step's outputs, by rover, for sim/batch.py) */
        terminated_out[index[i]] = (uint8_t)(terminated ? 1 : 0);
        truncated_out[index[i]] = (uint8_t)(r->truncated ? 1 : 0);
        if (g_profile) {
            g_phase[0] += t1 - t0;
            g_phase[1] += t2 - t1;
            g_phase[2] += now_s() - t2;
        }
    }
}
