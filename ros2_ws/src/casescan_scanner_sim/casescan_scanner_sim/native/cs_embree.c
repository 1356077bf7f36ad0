/*
 * casescan native laser kernel: the per-ray part of the laser scanner model
 * (casescan_scanner_sim.core.laser) on Embree 4, without the Python interpreter.
 *
 * Built and loaded by casescan_scanner_sim.core.native (ctypes); linked against the
 * Embree 4 library that the embreex wheel ships. The Embree declarations below are the
 * subset of the public Embree 4 API this file uses (rtcore.h, rtcore_ray.h,
 * rtcore_scene.h, rtcore_geometry.h); the wheel ships no headers.
 *
 * Units: metres, float32, workpiece frame. Every ray is processed independently, so
 * results never depend on the number of threads.
 *
 * Floating point: compiled without FMA contraction (-ffp-contract=off), the filters use
 * the same float32 operations in the same order as the numpy path of laser.py, so the
 * two paths take the same decisions on the same Embree hits.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------- Embree 4 subset */
typedef void *RTCDevice;
typedef void *RTCScene;
typedef void *RTCGeometry;

#define RTC_INVALID_ID 0xffffffffu
#define RTC_GEOMETRY_TYPE_TRIANGLE 0
#define RTC_BUFFER_TYPE_INDEX 0
#define RTC_BUFFER_TYPE_VERTEX 1
#define RTC_FORMAT_UINT3 0x5003
#define RTC_FORMAT_FLOAT3 0x9003
#define RTC_FEATURE_FLAG_ALL 0xffffffffu

typedef struct __attribute__((aligned(16))) {
    float org_x, org_y, org_z, tnear;
    float dir_x, dir_y, dir_z, time;
    float tfar;
    unsigned int mask, id, flags;
} RTCRay;

typedef struct __attribute__((aligned(16))) {
    float Ng_x, Ng_y, Ng_z, u, v;
    unsigned int primID, geomID;
    unsigned int instID[1];
    unsigned int instPrimID[1]; /* present when Embree has instance arrays; spare else */
} RTCHit;

typedef struct {
    RTCRay ray;
    RTCHit hit;
} RTCRayHit;

/* RTCIntersectArguments / RTCOccludedArguments (same layout), with room for the
 * optional minWidthDistanceFactor. */
typedef struct __attribute__((aligned(16))) {
    int flags;
    unsigned int feature_mask;
    void *context;
    void *filter;
    void *callback;
    float min_width_distance_factor;
    float spare[3];
} RTCArguments;

RTCDevice rtcNewDevice(const char *config);
void rtcReleaseDevice(RTCDevice device);
int rtcGetDeviceError(RTCDevice device);
RTCScene rtcNewScene(RTCDevice device);
void rtcReleaseScene(RTCScene scene);
void rtcSetSceneBuildQuality(RTCScene scene, int quality);
void rtcCommitScene(RTCScene scene);
RTCGeometry rtcNewGeometry(RTCDevice device, int type);
void *rtcSetNewGeometryBuffer(RTCGeometry geometry, int type, unsigned int slot, int format,
                              size_t byte_stride, size_t item_count);
void rtcCommitGeometry(RTCGeometry geometry);
unsigned int rtcAttachGeometry(RTCScene scene, RTCGeometry geometry);
void rtcReleaseGeometry(RTCGeometry geometry);
void rtcIntersect1(RTCScene scene, RTCRayHit *rayhit, RTCArguments *args);
void rtcOccluded1(RTCScene scene, RTCRay *ray, RTCArguments *args);

/* ------------------------------------------------------------- version */
/* Bumped whenever a signature or a struct below changes (checked by native.py). */
int cs_abi_version(void) { return 2; }

/* ------------------------------------------------------------- scenes */
void *cs_device_new(void) { return rtcNewDevice("verbose=0"); }

void cs_device_release(void *device) { rtcReleaseDevice(device); }

int cs_device_error(void *device) { return rtcGetDeviceError(device); }

/* quality: 0 low, 1 medium, 2 high (Embree's RTCBuildQuality). */
void *cs_scene_new(void *device, int quality) {
    RTCScene scene = rtcNewScene(device);
    if (scene) rtcSetSceneBuildQuality(scene, quality);
    return scene;
}

void cs_scene_release(void *scene) { rtcReleaseScene(scene); }

/* Add a triangle mesh; returns its geometry id (0, 1, ... in call order) or -1. */
long cs_scene_add_mesh(void *device, void *scene, const float *vertices, long n_vertices,
                       const uint32_t *faces, long n_faces) {
    RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
    if (!geom) return -1;
    float *vb = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                        3 * sizeof(float), (size_t)n_vertices);
    uint32_t *ib = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(uint32_t), (size_t)n_faces);
    if (!vb || !ib) {
        rtcReleaseGeometry(geom);
        return -1;
    }
    memcpy(vb, vertices, (size_t)n_vertices * 3 * sizeof(float));
    memcpy(ib, faces, (size_t)n_faces * 3 * sizeof(uint32_t));
    rtcCommitGeometry(geom);
    unsigned int id = rtcAttachGeometry(scene, geom);
    rtcReleaseGeometry(geom);
    return id == RTC_INVALID_ID ? -1 : (long)id;
}

/* Build the BVH; returns the device error code (0 = none). */
int cs_scene_commit(void *device, void *scene) {
    rtcCommitScene(scene);
    return rtcGetDeviceError(device);
}

static void init_args(RTCArguments *args) {
    memset(args, 0, sizeof *args);
    args->feature_mask = RTC_FEATURE_FLAG_ALL;
}

static void set_ray(RTCRay *r, float ox, float oy, float oz, float dx, float dy, float dz,
                    float tfar) {
    r->org_x = ox; r->org_y = oy; r->org_z = oz; r->tnear = 0.0f;
    r->dir_x = dx; r->dir_y = dy; r->dir_z = dz; r->time = 0.0f;
    r->tfar = tfar; r->mask = 0xffffffffu; r->id = 0; r->flags = 0;
}

/* Closest hit of one ray from o along d within tfar (rh holds the answer). */
static void closest_hit(RTCScene scene, const float o[3], const float d[3], float tfar,
                        RTCRayHit *rh, RTCArguments *args) {
    set_ray(&rh->ray, o[0], o[1], o[2], d[0], d[1], d[2], tfar);
    rh->hit.geomID = RTC_INVALID_ID;
    rh->hit.primID = RTC_INVALID_ID;
    rh->hit.instID[0] = RTC_INVALID_ID;
    rtcIntersect1(scene, rh, args);
}

/* ------------------------------------------------------------- threads */
typedef void *(*worker_fn)(void *);

/* Run fn on n_jobs job structs (job i on thread i; job 0 on the caller). */
static void run_jobs(worker_fn fn, void *jobs, size_t job_size, int n_jobs) {
    pthread_t threads[16];
    int started[16] = {0};
    for (int k = 1; k < n_jobs; k++)
        started[k] = pthread_create(&threads[k], NULL, fn, (char *)jobs + k * job_size) == 0;
    for (int k = 1; k < n_jobs; k++)
        if (!started[k]) fn((char *)jobs + k * job_size);  /* no thread: run it here */
    fn(jobs);
    for (int k = 1; k < n_jobs; k++)
        if (started[k]) pthread_join(threads[k], NULL);
}

static int clamp_threads(int n_threads, long n, long min_per_thread) {
    if (n_threads < 1) n_threads = 1;
    if (n_threads > 16) n_threads = 16;
    long most = n / (min_per_thread > 0 ? min_per_thread : 1);
    if (most < 1) most = 1;
    return n_threads > most ? (int)most : n_threads;
}

/* ------------------------------------------------------------- raw queries */
typedef struct {
    void *scene;
    long a, b;
    const float *org, *dir;
    float *tfar;            /* in: tfar, out: hit distance (closest hit) */
    int32_t *geom, *prim;   /* out (closest hit) */
    float *ng;              /* out: unnormalised geometric normal (closest hit) */
    int8_t *occluded;       /* out (occlusion) */
    float tfar_all;         /* occlusion: tfar of every ray when tfar == NULL */
} RawJob;

static void *intersect_worker(void *p) {
    RawJob *j = p;
    RTCArguments args;
    init_args(&args);
    RTCRayHit rh;
    for (long i = j->a; i < j->b; i++) {
        closest_hit(j->scene, j->org + 3 * i, j->dir + 3 * i, j->tfar[i], &rh, &args);
        j->tfar[i] = rh.ray.tfar;
        j->geom[i] = rh.hit.geomID == RTC_INVALID_ID ? -1 : (int32_t)rh.hit.geomID;
        j->prim[i] = rh.hit.geomID == RTC_INVALID_ID ? -1 : (int32_t)rh.hit.primID;
        j->ng[3 * i] = rh.hit.Ng_x;
        j->ng[3 * i + 1] = rh.hit.Ng_y;
        j->ng[3 * i + 2] = rh.hit.Ng_z;
    }
    return NULL;
}

static void *occluded_worker(void *p) {
    RawJob *j = p;
    RTCArguments args;
    init_args(&args);
    RTCRay r;
    for (long i = j->a; i < j->b; i++) {
        const float *o = j->org + 3 * i, *d = j->dir + 3 * i;
        set_ray(&r, o[0], o[1], o[2], d[0], d[1], d[2], j->tfar ? j->tfar[i] : j->tfar_all);
        rtcOccluded1(j->scene, &r, &args);
        j->occluded[i] = r.tfar < 0.0f;   /* Embree sets tfar = -inf on occlusion */
    }
    return NULL;
}

/* Closest hit of n rays (geom = -1 on a miss; tfar, prim and ng undefined there). */
void cs_intersect(void *scene, long n, const float *org, const float *dir, float *tfar,
                  int32_t *geom, int32_t *prim, float *ng, int n_threads) {
    RawJob jobs[16];
    int nt = clamp_threads(n_threads, n, 1024);
    for (int k = 0; k < nt; k++) {
        RawJob j = {scene, n * k / nt, n * (k + 1) / nt, org, dir, tfar, geom, prim, ng,
                    NULL, 0.0f};
        jobs[k] = j;
    }
    run_jobs(intersect_worker, jobs, sizeof(RawJob), nt);
}

/* Occlusion of n rays within tfar (array, or tfar_all when tfar is NULL). */
void cs_occluded(void *scene, long n, const float *org, const float *dir, const float *tfar,
                 float tfar_all, int8_t *occluded, int n_threads) {
    RawJob jobs[16];
    int nt = clamp_threads(n_threads, n, 1024);
    for (int k = 0; k < nt; k++) {
        RawJob j = {scene, n * k / nt, n * (k + 1) / nt, org, dir, (float *)tfar, NULL, NULL,
                    NULL, occluded, tfar_all};
        jobs[k] = j;
    }
    run_jobs(occluded_worker, jobs, sizeof(RawJob), nt);
}

/* ------------------------------------------------------------- laser pattern */
/*
 * Rays of K frames on the laser lines (laser.py LaserScanner._sample_pattern, same
 * double-precision operations in the same order): ray j of frame k has the stratified
 * key j + jitter[k, j] in [0, n) and lies on the first line l whose cumulative length
 * cum[k, l] / step[k] is not below its key (the last line takes the rest), at arc
 * position key * step[k] + off[k, l] along that line.
 */
typedef struct {
    long k0, k1, n, n_lines;
    const double *jitter, *cum, *off, *pu, *pv, *step, *eu, *ev;
    double tan_u, tan_v;
    const float *rot;          /* (K, 3, 3) scanner -> workpiece rotation, float32 */
    const int32_t *frame_index;
    float standoff_max;
    float *dir, *dz, *tmax;
    uint16_t *line;
    int32_t *frame;
} PatternJob;

static void *pattern_worker(void *arg) {
    PatternJob *j = arg;
    const long n = j->n, nl = j->n_lines;
    for (long k = j->k0; k < j->k1; k++) {
        const double f0 = (double)k * (double)n;
        const double step = j->step[k];
        const float *R = j->rot + 9 * k;
        long l = 0;
        for (long r = 0; r < n; r++) {
            long i = k * n + r;
            double key = (double)r + j->jitter[i];
            while (l < nl - 1 && !(key + f0 <= j->cum[k * nl + l] / step + f0)) l++;
            double sp = key * step + j->off[k * nl + l];
            double u = j->pu[k * nl + l] + sp * j->eu[l];
            double v = j->pv[k * nl + l] + sp * j->ev[l];
            u = u < -1.0 ? -1.0 : (u > 1.0 ? 1.0 : u);
            v = v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v);
            u *= j->tan_u;
            v *= j->tan_v;
            double inv = u * u;
            inv += v * v;
            inv += 1.0;
            inv = 1.0 / sqrt(inv);
            float s0 = (float)(u * inv), s1 = (float)(v * inv), s2 = (float)inv;
            for (int a = 0; a < 3; a++) {
                float w = s0 * R[3 * a];
                w += s1 * R[3 * a + 1];
                w += s2 * R[3 * a + 2];
                j->dir[3 * i + a] = w;
            }
            j->dz[i] = s2;
            j->tmax[i] = j->standoff_max / s2;
            j->line[i] = (uint16_t)l;
            j->frame[i] = j->frame_index[k];
        }
    }
    return NULL;
}

/* Sample n rays on the n_lines lines of each of K frames (arrays as in PatternJob, K x L
 * tables row-major) and turn them into workpiece-frame rays. Returns 0, -1 on bad input. */
int cs_pattern(long n_frames, long n, long n_lines, const double *jitter, const double *cum,
               const double *off, const double *pu, const double *pv, const double *step,
               const double *eu, const double *ev, double tan_u, double tan_v,
               const float *rot, const int32_t *frame_index, float standoff_max, float *dir,
               float *dz, float *tmax, uint16_t *line, int32_t *frame, int n_threads) {
    if (n_frames < 0 || n < 0 || n_lines < 1 || n_lines > 65536) return -1;
    if (n_frames == 0 || n == 0) return 0;
    PatternJob jobs[16];
    int nt = clamp_threads(n_threads, n_frames * n, 4096);
    if (nt > n_frames) nt = (int)n_frames;
    for (int k = 0; k < nt; k++) {
        PatternJob j = {n_frames * k / nt, n_frames * (k + 1) / nt, n, n_lines, jitter, cum,
                        off, pu, pv, step, eu, ev, tan_u, tan_v, rot, frame_index,
                        standoff_max, dir, dz, tmax, line, frame};
        jobs[k] = j;
    }
    run_jobs(pattern_worker, jobs, sizeof(PatternJob), nt);
    return 0;
}

/* ------------------------------------------------------------- laser frames */
/* Outcome codes: number of nested filters passed (laser.py _MISS ... _KEPT). */
enum { C_MISS = 0, C_OCCLUDER = 1, C_INCIDENCE = 2, C_BAND = 3, C_CAMERA = 4, C_KEPT = 5 };

typedef struct {
    float cos2_max_incidence;  /* cos(max_incidence)^2 */
    float standoff_min, standoff_max, standoff, accuracy;
    float surface_eps;         /* camera-ray origin offset along the normal (m) */
    float camera_tfar;         /* camera rays end at this fraction of the segment */
    int32_t measure_occluders; /* 1: points on occluder meshes count */
    int32_t check_cameras;     /* 0: no stereo test */
} ScanParams;

typedef struct {
    void *scene;
    long a, b;
    const ScanParams *p;
    const float *dir;          /* (n, 3) world directions */
    const float *origin;       /* (K, 3) scanner origins per frame */
    const int32_t *frame;      /* (n,) frame of each ray */
    const float *tmax;         /* (n,) primary tfar */
    const float *dz;           /* (n,) viewing-axis component of the scanner-frame dir */
    const float *eps;          /* (n,) standard normal noise or NULL */
    const float *cams;         /* (2, K, 3) camera centres */
    long n_frames;
    int8_t *code;              /* out (n,) */
    float *points;             /* out (n, 3): noisy point (valid for code == KEPT) */
    float *intensity;          /* out (n,) */
    float *normals;            /* out (n, 3) unit normal facing the scanner */
    long camera_rays;          /* out: camera occlusion queries made */
} ScanJob;

/* Does nothing block the segment from st (a camera-ray start) to the camera centre? */
static int camera_visible(ScanJob *j, const float st[3], const float cam[3],
                          RTCArguments *args) {
    RTCRay r;
    set_ray(&r, st[0], st[1], st[2], cam[0] - st[0], cam[1] - st[1], cam[2] - st[2],
            j->p->camera_tfar);
    rtcOccluded1(j->scene, &r, args);
    j->camera_rays++;
    return !(r.tfar < 0.0f);   /* Embree sets tfar = -inf on occlusion */
}

static void *scan_worker(void *arg) {
    ScanJob *j = arg;
    const ScanParams *p = j->p;
    RTCArguments args;
    init_args(&args);
    RTCRayHit rh;
    for (long i = j->a; i < j->b; i++) {
        const float *d = j->dir + 3 * i;
        const float *o = j->origin + 3 * (long)j->frame[i];
        closest_hit(j->scene, o, d, j->tmax[i], &rh, &args);
        int hit = rh.hit.geomID != RTC_INVALID_ID;
        int ok = p->measure_occluders ? hit : (hit && rh.hit.geomID == 0);
        float gx = rh.hit.Ng_x, gy = rh.hit.Ng_y, gz = rh.hit.Ng_z;
        float t = rh.ray.tfar;
        int ok_inc = 0, ok_band = 0;
        float dot = 0.0f, nn2 = 0.0f, tn = t;
        if (ok) {
            float tmp;
            dot = d[0] * gx;
            tmp = d[1] * gy;
            dot += tmp;
            tmp = d[2] * gz;
            dot += tmp;
            nn2 = gx * gx;
            tmp = gy * gy;
            nn2 += tmp;
            tmp = gz * gz;
            nn2 += tmp;
            float lim = nn2 * p->cos2_max_incidence;
            ok_inc = dot * dot >= lim;
            if (j->eps) {
                tn = j->eps[i] * p->accuracy;
                tn += t;
            }
            float depth = tn * j->dz[i];
            ok_band = ok_inc && depth >= p->standoff_min && depth <= p->standoff_max;
        }
        j->code[i] = (int8_t)(hit + ok + ok_inc + ok_band);
        if (!ok_band) continue;
        float inv_len = sqrtf(nn2);
        inv_len = 1.0f / inv_len;
        float cos_i = fabsf(dot) * inv_len;
        float s = -copysignf(inv_len, dot);
        float n[3] = {gx * s, gy * s, gz * s};
        float *no = j->normals + 3 * i;
        no[0] = n[0]; no[1] = n[1]; no[2] = n[2];
        float *pt = j->points + 3 * i;
        pt[0] = d[0] * tn; pt[0] += o[0];
        pt[1] = d[1] * tn; pt[1] += o[1];
        pt[2] = d[2] * tn; pt[2] += o[2];
        float rr = p->standoff / tn;
        rr *= rr;
        rr *= cos_i;
        j->intensity[i] = rr;
        if (!p->check_cameras) {
            j->code[i] = C_KEPT;
            continue;
        }
        float st[3];
        for (int c = 0; c < 3; c++) {
            st[c] = d[c] * t;
            st[c] += o[c];
            st[c] += n[c] * p->surface_eps;
        }
        const float *cam[2];
        int facing = 1;
        for (int c = 0; c < 2; c++) {
            cam[c] = j->cams + 3 * ((long)c * j->n_frames + j->frame[i]);
            float v0 = cam[c][0] - st[0], v1 = cam[c][1] - st[1], v2 = cam[c][2] - st[2];
            float f = v0 * n[0];
            f += v1 * n[1];
            f += v2 * n[2];
            facing &= f > 0.0f;
        }
        /* the second camera only when the first one sees the point */
        if (facing && camera_visible(j, st, cam[0], &args)
            && camera_visible(j, st, cam[1], &args))
            j->code[i] = C_KEPT;
    }
    return NULL;
}

/* Cast and filter n primary rays of a batch of n_frames frames (see ScanJob for the
 * arrays). Returns the number of camera occlusion queries made, or -1 on bad input. */
long cs_scan(void *scene, const ScanParams *params, long n, long n_frames, const float *dir,
             const float *origin, const int32_t *frame, const float *tmax, const float *dz,
             const float *eps, const float *cams, int8_t *code, float *points,
             float *intensity, float *normals, int n_threads) {
    if (n < 0 || n_frames < 0 || !params) return -1;
    if (n == 0) return 0;
    ScanJob jobs[16];
    int nt = clamp_threads(n_threads, n, 2048);
    for (int k = 0; k < nt; k++) {
        ScanJob j = {scene, n * k / nt, n * (k + 1) / nt, params, dir, origin, frame, tmax,
                     dz, eps, cams, n_frames, code, points, intensity, normals, 0};
        jobs[k] = j;
    }
    run_jobs(scan_worker, jobs, sizeof(ScanJob), nt);
    long rays = 0;
    for (int k = 0; k < nt; k++) rays += jobs[k].camera_rays;
    return rays;
}
