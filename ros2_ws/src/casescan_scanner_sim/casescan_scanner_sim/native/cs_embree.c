/*
 * casescan native laser kernel: the per-ray part of the laser scanner model
 * (casescan_scanner_sim.core.laser, backend core/laser_native.py) on Embree 4, without
 * the Python interpreter, including the certified stereo-camera test (see its section).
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
 * the same float32 operations in the same order as core/laser_embreex.py, so the
 * two paths take the same decisions on the same Embree hits.
 */
#include <math.h>
#include <pthread.h>
#include <time.h>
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
int cs_abi_version(void) { return 3; }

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

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static int64_t cpu_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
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
 * Rays of K frames on the laser lines (core/laser_pattern.py sample_pattern, same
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

/* ------------------------------------------------------------- certified stereo visibility */
/*
 * check_cameras == 2: the two camera occlusion tests of every point without an Embree
 * query per point, with the decisions of the per-point query (check_cameras == 1).
 *
 * A point's camera ray runs from st (the hit point lifted surface_eps off its triangle T
 * along the normal) along the float32 direction cam - st: Embree tests the segment
 * st -> E, E = st + (cam - st). For one camera and a group of consecutive frames whose
 * camera centres lie within rho of their mean c0:
 *  1. the points are projected from c0 (image u, v; depth z along the view axis z0) into
 *     a grid over their image;
 *  2. the pieces that can cross a segment - found in a BVH built once, by the cone through
 *     the points' image - are projected and rasterised into the grid, their image grown
 *     by the parallax of a camera up to rho off c0 (a crossing at depth z moves by at most
 *     rho (1 + |u|) (z_p - z) / ((z_p - rho) z) in the image) and by the rays' lift, and
 *     kept only in cells holding a point at least as deep;
 *  3. every segment of a point on T stays lift - margin above T's plane (both its ends
 *     do), so only pieces that share a cell with one of T's pieces, are not all deeper,
 *     have an overlapping image and reach above T's plane can meet it: T's "dangerous"
 *     pieces. A triangle without any is clear: its points are visible;
 *  4. the other points are tested against their triangle's dangerous pieces: a cheap
 *     image / depth / plane test, then the exact test in double precision ("certainly not
 *     crossed" when both ends lie on one side of the piece's triangle's plane by more than
 *     a margin, or the crossing point lies outside an edge by more than a margin;
 *     "certainly crossed" when the ends lie on both sides and the crossing point inside
 *     every edge by the margins);
 *  5. what stays uncertain gets the Embree query (cs_scan).
 * The margins bound the float32 error of Embree's own test of the same segment (distances
 * up to VIS_L, ill-shaped triangles and grazing crossings get larger ones). Triangles
 * nearer the camera than half the points' depth are tested exactly against every point of
 * the group. Long triangles are cut into pieces of at most about VIS_PIECE median edges
 * (the image tests use the piece, the exact test the triangle).
 */
#define VIS_LEAF 4
#define VIS_STACK 256
#define VIS_M0 2e-6        /* m: base margin of every certain decision */
#define VIS_L 1.5          /* m: largest distance between a ray and a triangle assumed */
#define VIS_PAD 4e-7       /* image units: padding of rasterised spans (the points' image
                              is binned from float32 values) */
#define VIS_MAX_NEAR 256   /* more triangles near the camera: the group goes to Embree */
#define VIS_PIECE 3.0      /* longest piece edge / median triangle edge */
#define VIS_WORKERS 16

typedef struct {
    double n[3], d;        /* unit normal (0 for a degenerate triangle), n . x = d */
    float v[9];            /* vertices (float32, as given to Embree) */
    float mplane;          /* margin of the side-of-plane decisions (m) */
    float medge;           /* edge margin numerator (m; divided by the crossing's sine) */
} VisTri;

typedef struct {
    float v[9];            /* piece vertices (inside its triangle) */
    float n[3], d;         /* its triangle's plane in float32 (the cheap plane test) */
    float mplane;          /* its triangle's plane margin + the float32 error of that test */
    float medge;           /* its triangle's edge margin numerator */
    int32_t tri;           /* its triangle */
    int32_t pad;
} VisPiece;

typedef struct {
    float lo[3], hi[3];
    int32_t first, count;  /* count > 0: leaf of pieces [first, first + count);
                              count == 0: inner node with children first and first + 1 */
} VisNode;

/* Growable scratch buffer. */
typedef struct {
    void *p;
    size_t cap;
} Buf;

static void *buf_get(Buf *b, size_t bytes) {
    if (bytes > b->cap) {
        size_t cap = bytes + bytes / 2 + 4096;
        void *q = realloc(b->p, cap);
        if (!q) return NULL;
        b->p = q;
        b->cap = cap;
    }
    return b->p;
}

#define VIS_NBUF 15
typedef struct {
    Buf b[VIS_NBUF];
    int32_t stamp;         /* group counter: marks in B_MARK are valid for this group */
} VisScratch;

enum { B_PTS, B_CELL, B_ZMAX, B_TRIS, B_NEAR, B_PROJ, B_PAIRS, B_TSTART, B_TLIST, B_MARK,
       B_CLS, B_SEEN, B_DSTART, B_DANGER, B_DLIST };

static void vis_scratch_free(VisScratch *s) {
    for (int i = 0; i < VIS_NBUF; i++) {
        free(s->b[i].p);
        s->b[i].p = NULL;
        s->b[i].cap = 0;
    }
    s->stamp = 0;
}

typedef struct {
    long n_tri, n_piece, n_nodes, n_geom;
    double edge;           /* median edge length of the triangles (m) */
    int32_t *goff;         /* first triangle of each geometry (Embree geomID) */
    int32_t *remap;        /* input triangle index -> index in tri[] */
    VisTri *tri;
    VisPiece *piece;
    VisNode *node;
    pthread_mutex_t lock;              /* held by the cs_scan call that uses scratch[] */
    VisScratch scratch[VIS_WORKERS];   /* kept between calls: no page faults per call */
} VisAccel;

static inline long ifloor(double x) {
    long i = (long)x;
    return i - (x < (double)i);
}

static void vis_select(VisPiece *pc, float *cen, int axis, long a, long b, long k) {
    /* place the piece with the k-th smallest centroid along axis at pc[k] (quickselect;
     * pieces and their centroids cen (3 per piece) are swapped together) */
    while (b - a > 1) {
        float pivot = cen[3 * (a + (b - a) / 2) + axis];
        long i = a, j = b - 1;
        while (i <= j) {
            while (cen[3 * i + axis] < pivot) i++;
            while (cen[3 * j + axis] > pivot) j--;
            if (i <= j) {
                VisPiece t = pc[i];
                pc[i] = pc[j];
                pc[j] = t;
                for (int c = 0; c < 3; c++) {
                    float x = cen[3 * i + c];
                    cen[3 * i + c] = cen[3 * j + c];
                    cen[3 * j + c] = x;
                }
                i++;
                j--;
            }
        }
        if (k <= j) b = j + 1;
        else if (k >= i) a = i;
        else return;
    }
}

static void vis_build(VisAccel *A, float *cen, long a, long b, long ni, int depth) {
    VisNode *nd = &A->node[ni];
    float clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int c = 0; c < 3; c++) {
        nd->lo[c] = INFINITY;
        nd->hi[c] = -INFINITY;
    }
    for (long i = a; i < b; i++) {
        const float *t = A->piece[i].v;
        for (int k = 0; k < 3; k++)
            for (int c = 0; c < 3; c++) {
                if (t[3 * k + c] < nd->lo[c]) nd->lo[c] = t[3 * k + c];
                if (t[3 * k + c] > nd->hi[c]) nd->hi[c] = t[3 * k + c];
            }
        for (int c = 0; c < 3; c++) {
            if (cen[3 * i + c] < clo[c]) clo[c] = cen[3 * i + c];
            if (cen[3 * i + c] > chi[c]) chi[c] = cen[3 * i + c];
        }
    }
    int axis = 0;
    for (int c = 1; c < 3; c++)
        if (chi[c] - clo[c] > chi[axis] - clo[axis]) axis = c;
    if (b - a <= VIS_LEAF || !(chi[axis] > clo[axis]) || depth >= VIS_STACK / 2 - 2) {
        nd->first = (int32_t)a;
        nd->count = (int32_t)(b - a);
        return;
    }
    long mid = a + (b - a) / 2;
    vis_select(A->piece, cen, axis, a, b, mid);
    long c = A->n_nodes;
    A->n_nodes += 2;
    nd->first = (int32_t)c;
    nd->count = 0;
    vis_build(A, cen, a, mid, c, depth + 1);
    vis_build(A, cen, mid, b, c + 1, depth + 1);
}

void cs_vis_release(void *p) {
    VisAccel *A = p;
    if (!A) return;
    for (int k = 0; k < VIS_WORKERS; k++) vis_scratch_free(&A->scratch[k]);
    pthread_mutex_destroy(&A->lock);
    free(A->tri);
    free(A->piece);
    free(A->node);
    free(A->goff);
    free(A->remap);
    free(A);
}

static double vis_len(const float *a, const float *b) {  /* float vertices */
    double x = (double)b[0] - a[0], y = (double)b[1] - a[1], z = (double)b[2] - a[2];
    return sqrt(x * x + y * y + z * z);
}

static void vis_put(VisPiece *out, long k, const double *a, const double *b, const double *c,
                    int32_t tri) {
    if (!out) return;
    for (int i = 0; i < 3; i++) {
        out[k].v[i] = (float)a[i];
        out[k].v[3 + i] = (float)b[i];
        out[k].v[6 + i] = (float)c[i];
    }
    out[k].tri = tri;
}

/* Number of pieces of a triangle cut until no piece edge is much longer than lmax; with
 * out != NULL, also write them. A triangle whose shortest edge is short enough is cut
 * into k strips parallel to that edge (2 k - 1 pieces, edges up to 2 lmax), a larger one
 * is bisected across its longest edge first. */
static long vis_split(const double *v, double lmax, int32_t tri, VisPiece *out, int depth) {
    double l[3];
    for (int k = 0; k < 3; k++) {
        const double *a = v + 3 * k, *b = v + 3 * ((k + 1) % 3);
        l[k] = sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1])
                    + (b[2] - a[2]) * (b[2] - a[2]));
    }
    int kl = l[0] >= l[1] ? (l[0] >= l[2] ? 0 : 2) : (l[1] >= l[2] ? 1 : 2);
    int ks = l[0] <= l[1] ? (l[0] <= l[2] ? 0 : 2) : (l[1] <= l[2] ? 1 : 2);
    if (!(l[kl] > 2.0 * lmax) || depth >= 24) {
        vis_put(out, 0, v, v + 3, v + 6, tri);
        return 1;
    }
    if (l[ks] > lmax) {
        /* bisect across the longest edge (from vertex kl to kl + 1) */
        const double *a = v + 3 * kl, *b = v + 3 * ((kl + 1) % 3), *c = v + 3 * ((kl + 2) % 3);
        double t1[9], t2[9];
        for (int i = 0; i < 3; i++) {
            double mi = 0.5 * (a[i] + b[i]);
            t1[i] = a[i];
            t1[3 + i] = mi;
            t1[6 + i] = c[i];
            t2[i] = mi;
            t2[3 + i] = b[i];
            t2[6 + i] = c[i];
        }
        long n1 = vis_split(t1, lmax, tri, out, depth + 1);
        return n1 + vis_split(t2, lmax, tri, out ? out + n1 : NULL, depth + 1);
    }
    /* strips parallel to the shortest edge a b, towards the opposite vertex c */
    const double *a = v + 3 * ks, *b = v + 3 * ((ks + 1) % 3), *c = v + 3 * ((ks + 2) % 3);
    long k = (long)ceil(l[kl] / lmax), n = 0;
    for (long i = 0; i < k; i++) {
        double t0 = (double)i / (double)k, t1 = (double)(i + 1) / (double)k;
        double a0[3], b0[3], a1[3], b1[3];
        for (int j = 0; j < 3; j++) {
            a0[j] = a[j] + t0 * (c[j] - a[j]);
            b0[j] = b[j] + t0 * (c[j] - b[j]);
            a1[j] = i == k - 1 ? c[j] : a[j] + t1 * (c[j] - a[j]);
            b1[j] = i == k - 1 ? c[j] : b[j] + t1 * (c[j] - b[j]);
        }
        vis_put(out, n++, a0, b0, b1, tri);
        if (i < k - 1) vis_put(out, n++, a0, b1, a1, tri);
    }
    return n;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : (x > y);
}

/* Build the visibility accelerator of n_tri triangles given as (n_tri, 9) float32 vertices:
 * all geometries of the scene in geomID order, geometry g starting at triangle goff[g]
 * (n_geom entries). Returns NULL on bad input or when out of memory. */
void *cs_vis_new(const float *tv, long n_tri, const int32_t *goff, long n_geom) {
    if (n_tri < 1 || n_tri > 0x3fffffffL || n_geom < 1 || !goff || goff[0] != 0) return NULL;
    for (long k = 1; k < n_geom; k++)
        if (goff[k] < goff[k - 1] || goff[k] > n_tri) return NULL;
    VisAccel *A = calloc(1, sizeof *A);
    if (!A) return NULL;
    pthread_mutex_init(&A->lock, NULL);
    A->n_tri = n_tri;
    A->n_geom = n_geom;
    A->goff = malloc((size_t)n_geom * sizeof(int32_t));
    if (A->goff) memcpy(A->goff, goff, (size_t)n_geom * sizeof(int32_t));
    A->tri = malloc((size_t)n_tri * sizeof *A->tri);
    /* median edge length (of a sample) sets the longest piece edge */
    long ns = n_tri < 20000 ? n_tri : 20000;
    double *smp = malloc((size_t)ns * sizeof(double));
    if (!A->tri || !smp || !A->goff) {
        free(smp);
        cs_vis_release(A);
        return NULL;
    }
    for (long i = 0; i < ns; i++) {
        const float *t = tv + 9 * (i * (n_tri / ns));
        smp[i] = (vis_len(t, t + 3) + vis_len(t + 3, t + 6) + vis_len(t + 6, t)) / 3.0;
    }
    qsort(smp, (size_t)ns, sizeof(double), cmp_double);
    A->edge = smp[ns / 2];
    double lmax = VIS_PIECE * smp[ns / 2];
    free(smp);
    if (!(lmax > 0.0)) lmax = INFINITY;
    long np = 0;
    double dv[9];
    for (long i = 0; i < n_tri; i++) {
        for (int c = 0; c < 9; c++) dv[c] = tv[9 * i + c];
        np += vis_split(dv, lmax, (int32_t)i, NULL, 0);
    }
    float *cen = NULL;
    if (np <= 0x3fffffffL) {
        A->piece = malloc((size_t)np * sizeof *A->piece);
        A->node = malloc((size_t)(2 * np + 1) * sizeof *A->node);
        cen = malloc((size_t)np * 3 * sizeof *cen);
    }
    if (!A->piece || !A->node || !cen) {
        free(cen);
        cs_vis_release(A);
        return NULL;
    }
    A->n_piece = np;
    long o = 0;
    for (long i = 0; i < n_tri; i++) {
        for (int c = 0; c < 9; c++) dv[c] = tv[9 * i + c];
        o += vis_split(dv, lmax, (int32_t)i, A->piece + o, 0);
    }
    for (long i = 0; i < np; i++)
        for (int c = 0; c < 3; c++)
            cen[3 * i + c] = (A->piece[i].v[c] + A->piece[i].v[3 + c] + A->piece[i].v[6 + c])
                             / 3.0f;
    A->n_nodes = 1;
    vis_build(A, cen, 0, np, 0, 0);
    free(cen);
    /* triangles numbered in the order of their first piece in the BVH: what one group
     * touches lies together in memory (remap: input index -> this number) */
    A->remap = malloc((size_t)n_tri * sizeof(int32_t));
    int32_t *inv = malloc((size_t)n_tri * sizeof(int32_t));
    if (!A->remap || !inv) {
        free(inv);
        cs_vis_release(A);
        return NULL;
    }
    for (long i = 0; i < n_tri; i++) A->remap[i] = -1;
    long nt = 0;
    for (long i = 0; i < np; i++) {
        int32_t t = A->piece[i].tri;
        if (A->remap[t] < 0) {
            A->remap[t] = (int32_t)nt;
            inv[nt++] = t;
        }
        A->piece[i].tri = A->remap[t];
    }
    for (long i = 0; i < n_tri; i++) {
        VisTri *T = &A->tri[i];
        const float *s = tv + 9 * (long)inv[i];
        memcpy(T->v, s, sizeof T->v);
        double a[3], e1[3], e2[3];
        for (int c = 0; c < 3; c++) {
            a[c] = s[c];
            e1[c] = (double)s[3 + c] - s[c];
            e2[c] = (double)s[6 + c] - s[c];
        }
        double n0 = e1[1] * e2[2] - e1[2] * e2[1];
        double n1 = e1[2] * e2[0] - e1[0] * e2[2];
        double n2 = e1[0] * e2[1] - e1[1] * e2[0];
        double len = sqrt(n0 * n0 + n1 * n1 + n2 * n2);
        double l1 = vis_len(s, s + 3), l2 = vis_len(s, s + 6), l3 = vis_len(s + 3, s + 6);
        double lm = l1 > l2 ? (l1 > l3 ? l1 : l3) : (l2 > l3 ? l2 : l3);
        if (!(len > 1e-12 * l1 * l2) || !(len > 0.0)) {
            T->n[0] = T->n[1] = T->n[2] = 0.0;   /* degenerate: never certain */
            T->d = 0.0;
            T->mplane = INFINITY;
            T->medge = INFINITY;
            continue;
        }
        /* kappa: 1 / sine of the smallest angle, a bound of how badly float32 rounds the
         * triangle's normal (Embree computes it from the same edges) */
        double kappa = l1 * l2 / len, kb = l1 * l3 / len, kc = l2 * l3 / len;
        if (kb > kappa) kappa = kb;
        if (kc > kappa) kappa = kc;
        T->n[0] = n0 / len;
        T->n[1] = n1 / len;
        T->n[2] = n2 / len;
        T->d = T->n[0] * a[0] + T->n[1] * a[1] + T->n[2] * a[2];
        T->mplane = (float)(VIS_M0 + 4e-7 * VIS_L * (1.0 + kappa));
        T->medge = (float)(3e-7 * VIS_L + 1.5e-7 * kappa * lm);
    }
    free(inv);
    for (long i = 0; i < np; i++) {
        VisPiece *pc = &A->piece[i];
        const VisTri *T = &A->tri[pc->tri];
        for (int c = 0; c < 3; c++) pc->n[c] = (float)T->n[c];
        pc->d = (float)T->d;
        /* float32 evaluation of n . x - d for |x| <= VIS_L: within 1e-6 m of the double */
        pc->mplane = T->mplane < INFINITY ? T->mplane + 1e-6f : INFINITY;
        pc->medge = T->medge;
    }
    return A;
}

/* Point state while a group is tested. */
enum { VS_FREE = 0, VS_UNSURE = 1, VS_HIDDEN = 2 };

/* In-plane signed distance of x from the nearest edge line of T (positive inside). */
static inline double vis_edge_min(const VisTri *T, const double x[3]) {
    double gmin = INFINITY;
    for (int k = 0; k < 3; k++) {
        const float *a = T->v + 3 * k, *b = T->v + 3 * ((k + 1) % 3);
        double e[3] = {(double)b[0] - a[0], (double)b[1] - a[1], (double)b[2] - a[2]};
        double w[3] = {x[0] - a[0], x[1] - a[1], x[2] - a[2]};
        /* (n x e) . w / |e|: in-plane distance of x from the edge line */
        double q0 = T->n[1] * e[2] - T->n[2] * e[1];
        double q1 = T->n[2] * e[0] - T->n[0] * e[2];
        double q2 = T->n[0] * e[1] - T->n[1] * e[0];
        double g = (q0 * w[0] + q1 * w[1] + q2 * w[2])
                   / sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        if (g < gmin) gmin = g;
    }
    return gmin;
}

/* Exact test of segment P -> E (double) against triangle T.
 * side: sign of n . E - d when certain for the whole group, else 0.
 * Returns VS_FREE (certainly not crossed), VS_HIDDEN (certainly crossed) or VS_UNSURE. */
static int vis_test(const VisTri *T, const double *P, const double *E, int side) {
    double fs = T->n[0] * P[0] + T->n[1] * P[1] + T->n[2] * P[2] - T->d;
    double m = T->mplane;
    if (side > 0 ? fs > m : (side < 0 ? fs < -m : 0)) return VS_FREE;
    double fe = T->n[0] * E[0] + T->n[1] * E[1] + T->n[2] * E[2] - T->d;
    if ((fs > m && fe > m) || (fs < -m && fe < -m)) return VS_FREE;
    if (!(m < INFINITY) || !(fabs(fe) > m)) return VS_UNSURE;   /* degenerate; camera end
                                                                   near the plane */
    double dl2 = 0.0;
    for (int c = 0; c < 3; c++) dl2 += (E[c] - P[c]) * (E[c] - P[c]);
    double sinphi = fabs(fs - fe) / sqrt(dl2);
    double me = VIS_M0 + T->medge / sinphi;
    if (!(fabs(fs) > m)) {
        /* the start lies near the plane: only the part of the segment within m of the
         * plane can touch T, and it lies within 2 m / sin(phi) of P */
        return vis_edge_min(T, P) < -(me + 2.0 * m / sinphi) ? VS_FREE : VS_UNSURE;
    }
    /* the ends lie on both sides: where does the segment cross the plane? */
    double t = fs / (fs - fe);
    double x[3];
    for (int c = 0; c < 3; c++) x[c] = P[c] + t * (E[c] - P[c]);
    double g = vis_edge_min(T, x);
    if (g < -me) return VS_FREE;
    return g > me ? VS_HIDDEN : VS_UNSURE;
}

/* What the per-point tests need of a projected piece. */
typedef struct {
    float e[9];            /* edge lines of its image: a u + b v + c, distance > 0 inside */
    float zmin;            /* nearest depth from c0 */
    float kpar;            /* parallax per unit of depth below the point */
    float eta;             /* image margin: Embree's float32 error and this float test */
    int32_t tri;           /* its triangle */
    int16_t side;          /* sign of n . E - d when certain for the group, else 0 */
    int16_t flat;          /* image too thin for edge lines: no image test */
} VisImg;

typedef struct {
    long tests, slow, gathered, near, groups, bad, pieces, clear;
    int64_t cpu[5];        /* points, gather, raster, classify, test */
} VisCounts;

static int vis_side(const VisTri *T, const double c0[3], double rho) {
    double f = T->n[0] * c0[0] + T->n[1] * c0[1] + T->n[2] * c0[2] - T->d;
    double lim = rho + (double)T->mplane + 1e-6;
    return f > lim ? 1 : (f < -lim ? -1 : 0);
}

/* The same from a piece's float32 copy of the plane (mplane covers its rounding). */
static int vis_side_piece(const VisPiece *pc, const double c0[3], double rho) {
    double f = (double)pc->n[0] * c0[0] + (double)pc->n[1] * c0[1]
               + (double)pc->n[2] * c0[2] - (double)pc->d;
    double lim = rho + (double)pc->mplane + 1e-6;
    return f > lim ? 1 : (f < -lim ? -1 : 0);
}

static long vis_gather(const VisAccel *A, const double pl[5][4], const double nb[6], Buf *out) {
    long stack[VIS_STACK];
    int sp = 0;
    long n = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        const VisNode *nd = &A->node[stack[--sp]];
        int in = 1;
        for (int k = 0; k < 5 && in; k++) {
            double s = pl[k][3];
            for (int c = 0; c < 3; c++)
                s += pl[k][c] * (pl[k][c] > 0.0 ? (double)nd->hi[c] : (double)nd->lo[c]);
            if (s < 0.0) in = 0;
        }
        if (!in)
            in = nd->lo[0] <= nb[3] && nd->hi[0] >= nb[0] && nd->lo[1] <= nb[4]
                 && nd->hi[1] >= nb[1] && nd->lo[2] <= nb[5] && nd->hi[2] >= nb[2];
        if (!in) continue;
        if (nd->count == 0) {
            stack[sp++] = nd->first;
            stack[sp++] = nd->first + 1;
            continue;
        }
        int32_t *o = buf_get(out, (size_t)(n + nd->count) * sizeof(int32_t));
        if (!o) return -1;
        for (int32_t i = 0; i < nd->count; i++) o[n++] = nd->first + i;
    }
    return n;
}

typedef struct {
    const VisAccel *A;
    const float *st;        /* (n, 3) camera-ray starts */
    const float *cams;      /* (2, K, 3) camera centres */
    const int32_t *frame;   /* (n,) frame of each ray */
    const int32_t *tri;     /* (n,) triangle (VisAccel index) each ray hit */
    long n_frames;
    double cell_scale;      /* grid cell size / median edge (at the nearest point) */
    double lift;            /* camera rays start this far off the surface (surface_eps) */
} VisShared;

static double vis_eps(double zeta, double zmax, double rho, double umax) {
    if (zeta >= zmax) return 0.0;
    return 1.01 * rho * (1.0 + umax) * (zmax - zeta) / ((zmax - rho) * zeta) + 1e-12;
}

/* Camera-ray segment of ray i (st -> st + (cam - st) in float32, as Embree gets it). */
static void vis_segment(const VisShared *g, int cam, long i, double P[3], double E[3]) {
    const float *st = g->st + 3 * i;
    const float *cf = g->cams + 3 * (cam * g->n_frames + g->frame[i]);
    for (int c = 0; c < 3; c++) {
        float dir = cf[c] - st[c];
        P[c] = st[c];
        E[c] = (double)st[c] + (double)dir;
    }
}

/* The per-piece constants of the cheap tests. */
typedef struct {
    float e[9];            /* edge lines of the image: a u + b v + c, distance > 0 inside */
    float zmin, kpar, eta; /* nearest depth, parallax per depth, image margin */
    float n[3], d, lim;    /* plane, oriented to the camera's side; FREE above lim */
    int32_t side;          /* sign of n . E - d when certain for the group, else 0 */
    int32_t piece;         /* index in A->piece */
    int32_t tri;           /* its triangle */
} VisCheap;

/* What the classification of clear triangles needs of a projected piece (float32). */
typedef struct {
    float v[9];            /* vertices */
    float n[3], d;         /* its triangle's plane (float32) */
    float zmin, zmax;      /* depth range from c0 */
    float box[4];          /* grown image: u and v ranges */
    float mplane;          /* its triangle's plane margin (+ float32 error) */
    int32_t tri;           /* its triangle */
    int32_t l;             /* index of its triangle among the group's marked ones, or -1 */
    int32_t pad[3];
} VisCls;

/* Exact test of the segment of ray i against piece k's triangle (VS_* result). */
static int vis_exact(const VisShared *g, int cam, long i, const VisCheap *k, long *slow) {
    double P[3], E[3];
    vis_segment(g, cam, i, P, E);
    (*slow)++;
    return vis_test(&g->A->tri[k->tri], P, E, k->side);
}

/* Cheap tests of a point (image u, v, depth z, start x) against a piece: 0 when the piece
 * certainly does not cross its segment, 1 when the exact test must decide. */
static inline int vis_cheap(const VisCheap *k, float u, float v, float z, const float *x) {
    float dz = z - k->zmin;
    if (dz < -1e-6f) return 0;                         /* the piece lies behind */
    float r = -(dz * k->kpar + k->eta);
    if (k->e[0] * u + k->e[1] * v + k->e[2] < r || k->e[3] * u + k->e[4] * v + k->e[5] < r
        || k->e[6] * u + k->e[7] * v + k->e[8] < r)
        return 0;                                      /* outside the piece's image */
    if (k->n[0] * x[0] + k->n[1] * x[1] + k->n[2] * x[2] - k->d > k->lim)
        return 0;                                      /* the start on the camera's side */
    return 1;
}

/* The view of a group: the cameras' mean c0, their spread rho, the view axes, the nearest
 * point's depth and the largest image coordinate of the points. */
typedef struct {
    double c0[3], x0[3], y0[3], z0[3];
    double rho, zmin, um;
} VisView;

#define VIS_NOT_READY 99

/* Fill the cheap-test constants of piece k (image edge lines, depth, parallax, margins,
 * plane) the first time a point needs them. */
static void vis_fill(VisCheap *k, const VisPiece *pc, const VisView *w) {
    double pu[3], pv[3], zmin = INFINITY;
    double ulo = INFINITY, uhi = -INFINITY, vlo = INFINITY, vhi = -INFINITY;
    for (int a = 0; a < 3; a++) {
        double d[3];
        for (int c = 0; c < 3; c++) d[c] = (double)pc->v[3 * a + c] - w->c0[c];
        double z = d[0] * w->z0[0] + d[1] * w->z0[1] + d[2] * w->z0[2];
        if (z < zmin) zmin = z;
        pu[a] = (d[0] * w->x0[0] + d[1] * w->x0[1] + d[2] * w->x0[2]) / z;
        pv[a] = (d[0] * w->y0[0] + d[1] * w->y0[1] + d[2] * w->y0[2]) / z;
        if (pu[a] < ulo) ulo = pu[a];
        if (pu[a] > uhi) uhi = pu[a];
        if (pv[a] < vlo) vlo = pv[a];
        if (pv[a] > vhi) vhi = pv[a];
    }
    k->side = vis_side_piece(pc, w->c0, w->rho);
    /* image test: a point at depth zp sees the crossing within (zp - zmin) kpar of its
     * own image (1 / (zp - rho) <= 1 / (Zmin - rho)); eta: Embree's float32 error and
     * the float32 rounding of this test */
    k->zmin = (float)zmin;
    k->kpar = (float)(1.02 * w->rho * (1.0 + w->um) / ((w->zmin - w->rho) * zmin) + 1e-12);
    k->eta = (float)(4.0 * (VIS_M0 + (double)pc->medge) / zmin + 2e-6);
    /* plane test: FREE when the start lies on the camera's side by the margin */
    float sgn = k->side < 0 ? -1.0f : 1.0f;
    for (int c = 0; c < 3; c++) k->n[c] = sgn * pc->n[c];
    k->d = sgn * pc->d;
    k->lim = k->side != 0 ? pc->mplane : INFINITY;
    double ar = (pu[1] - pu[0]) * (pv[2] - pv[0]) - (pu[2] - pu[0]) * (pv[1] - pv[0]);
    double sc = (uhi - ulo) + (vhi - vlo);
    if (fabs(ar) > 1e-9 * sc * sc) {
        double sg = ar > 0.0 ? 1.0 : -1.0;
        for (int a = 0; a < 3; a++) {
            int l = (a + 1) % 3;
            double du = pu[l] - pu[a], dv = pv[l] - pv[a];
            double il = sg / sqrt(du * du + dv * dv);
            double ea = -dv * il, eb = du * il;
            k->e[3 * a] = (float)ea;
            k->e[3 * a + 1] = (float)eb;
            k->e[3 * a + 2] = (float)(-(ea * pu[a] + eb * pv[a]));
        }
    } else {
        for (int a = 0; a < 9; a++) k->e[a] = 0.0f;   /* thin image: no image test */
        k->e[2] = k->e[5] = k->e[8] = INFINITY;
    }
}

/* Test the m rays ids[] of frames [f0, f1) against camera cam (steps 1-4 of the section
 * comment); res[ray] = 1 visible, 0 hidden, 2 uncertain. Returns 0, or -1 when out of
 * memory. */
static int vis_group(const VisShared *g, int cam, const int32_t *ids, long m, long f0,
                     long f1, int8_t *res, VisScratch *s, VisCounts *cnt) {
    int64_t tc = cpu_ns(), tn;
#define VIS_TICK(k) (tn = cpu_ns(), cnt->cpu[k] += tn - tc, tc = tn)
    const VisAccel *A = g->A;
    double c0[3] = {0.0, 0.0, 0.0}, rho = 0.0;
    for (long f = f0; f < f1; f++)
        for (int c = 0; c < 3; c++) c0[c] += g->cams[3 * (cam * g->n_frames + f) + c];
    for (int c = 0; c < 3; c++) c0[c] /= (double)(f1 - f0);
    for (long f = f0; f < f1; f++) {
        const float *cf = g->cams + 3 * (cam * g->n_frames + f);
        double d0 = cf[0] - c0[0], d1 = cf[1] - c0[1], d2 = cf[2] - c0[2];
        double r = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
        if (r > rho) rho = r;
    }
    rho += 1e-7;            /* the segment ends at st + (cam - st) in float32, not at cam */
    cnt->groups++;
    /* view axis: from c0 to the points' mean (of a sample) */
    double mean[3] = {0.0, 0.0, 0.0};
    long stride = m / 256 + 1, n_mean = 0;
    for (long j = 0; j < m; j += stride, n_mean++)
        for (int c = 0; c < 3; c++) mean[c] += g->st[3 * (long)ids[j] + c];
    double z0[3], x0[3], y0[3];
    for (int c = 0; c < 3; c++) z0[c] = mean[c] / (double)n_mean - c0[c];
    double zl = sqrt(z0[0] * z0[0] + z0[1] * z0[1] + z0[2] * z0[2]);
    if (!(zl > 1e-6)) {
        for (long j = 0; j < m; j++) res[ids[j]] = 2;
        cnt->bad += m;
        return 0;
    }
    for (int c = 0; c < 3; c++) z0[c] /= zl;
    double ax[3] = {0.0, 0.0, 0.0};
    ax[fabs(z0[0]) < 0.6 ? 0 : 1] = 1.0;
    double az = ax[0] * z0[0] + ax[1] * z0[1] + ax[2] * z0[2];
    for (int c = 0; c < 3; c++) x0[c] = ax[c] - az * z0[c];
    double xl = sqrt(x0[0] * x0[0] + x0[1] * x0[1] + x0[2] * x0[2]);
    for (int c = 0; c < 3; c++) x0[c] /= xl;
    y0[0] = z0[1] * x0[2] - z0[2] * x0[1];
    y0[1] = z0[2] * x0[0] - z0[0] * x0[2];
    y0[2] = z0[0] * x0[1] - z0[1] * x0[0];
    /* points: image and depth (float32, also for the binning); depth -1 when too near */
    float *pf = buf_get(&s->b[B_PTS], (size_t)m * 3 * sizeof(float));
    if (!pf) return -1;
    double U0 = INFINITY, U1 = -INFINITY, V0 = INFINITY, V1 = -INFINITY;
    double Zmin = INFINITY, Zmax = -INFINITY;
    double zok = 20.0 * rho > 0.02 ? 20.0 * rho : 0.02;
    double plo[3] = {INFINITY, INFINITY, INFINITY}, phi[3] = {-INFINITY, -INFINITY, -INFINITY};
    long n_ok = 0;
    for (long j = 0; j < m; j++) {
        const float *st = g->st + 3 * (long)ids[j];
        double w0 = st[0] - c0[0], w1 = st[1] - c0[1], w2 = st[2] - c0[2];
        double z = w0 * z0[0] + w1 * z0[1] + w2 * z0[2];
        if (!(z > zok)) {           /* too near the camera or behind it: Embree decides */
            pf[3 * j + 2] = -1.0f;
            continue;
        }
        double iz = 1.0 / z;
        float u = (float)((w0 * x0[0] + w1 * x0[1] + w2 * x0[2]) * iz);
        float v = (float)((w0 * y0[0] + w1 * y0[1] + w2 * y0[2]) * iz);
        pf[3 * j] = u;
        pf[3 * j + 1] = v;
        pf[3 * j + 2] = (float)z;
        if (u < U0) U0 = u;
        if (u > U1) U1 = u;
        if (v < V0) V0 = v;
        if (v > V1) V1 = v;
        if (z < Zmin) Zmin = z;
        if (z > Zmax) Zmax = z;
        for (int c = 0; c < 3; c++) {
            if (st[c] < plo[c]) plo[c] = st[c];
            if (st[c] > phi[c]) phi[c] = st[c];
        }
        n_ok++;
    }
    double z1 = 0.5 * Zmin;
    if (n_ok == 0 || !(z1 > 4.0 * rho)) {
        for (long j = 0; j < m; j++) res[ids[j]] = 2;
        cnt->bad += m;
        return 0;
    }
    double umax = fabs(U0) > fabs(U1) ? fabs(U0) : fabs(U1);
    double vmax = fabs(V0) > fabs(V1) ? fabs(V0) : fabs(V1);
    double um = umax > vmax ? umax : vmax;
    VisView view;
    memcpy(view.c0, c0, sizeof c0);
    memcpy(view.x0, x0, sizeof x0);
    memcpy(view.y0, y0, sizeof y0);
    memcpy(view.z0, z0, sizeof z0);
    view.rho = rho;
    view.zmin = Zmin;
    view.um = um;
    /* grid over the points' image: cells of cell_scale x the median edge at the nearest
     * point's depth; cell of each point and the deepest point of each cell */
    double h = g->cell_scale * A->edge / Zmin;
    if (!(h > 1e-9)) h = 1e-9;
    double gu = ceil((U1 - U0) / h), gv = ceil((V1 - V0) / h);
    double cap = 4.0 * (double)n_ok + 64.0;
    if (gu < 1.0) gu = 1.0;
    if (gv < 1.0) gv = 1.0;
    while (gu * gv > cap || gu > 4096.0 || gv > 4096.0) {
        gu = ceil(gu * 0.7);
        gv = ceil(gv * 0.7);
    }
    long Gu = (long)gu, Gv = (long)gv, nc = Gu * Gv;
    double ihu = U1 > U0 ? (double)Gu / (U1 - U0) : 0.0;
    double ihv = V1 > V0 ? (double)Gv / (V1 - V0) : 0.0;
    double hv = V1 > V0 ? (V1 - V0) / (double)Gv : 1.0;
    int32_t *cell = buf_get(&s->b[B_CELL], (size_t)m * sizeof(int32_t));
    float *zmx = buf_get(&s->b[B_ZMAX], (size_t)nc * sizeof(float));
    int32_t *tstart = buf_get(&s->b[B_TSTART], (size_t)(nc + 1) * sizeof(int32_t));
    if (!cell || !zmx || !tstart) return -1;
    for (long c = 0; c < nc; c++) zmx[c] = -INFINITY;
    for (long j = 0; j < m; j++) {
        if (pf[3 * j + 2] < 0.0f) {
            cell[j] = -1;
            continue;
        }
        long iu = ifloor(((double)pf[3 * j] - U0) * ihu);
        long iv = ifloor(((double)pf[3 * j + 1] - V0) * ihv);
        if (iu < 0) iu = 0;
        if (iu >= Gu) iu = Gu - 1;
        if (iv < 0) iv = 0;
        if (iv >= Gv) iv = Gv - 1;
        long c = iv * Gu + iu;
        cell[j] = (int32_t)c;
        if (pf[3 * j + 2] > zmx[c]) zmx[c] = pf[3 * j + 2];
    }
    VIS_TICK(0);
    /* candidate pieces: the cone through the points' image grown by the parallax at
     * depth z1 and cut at Zmax, or the box of the segments' parts nearer than z1 */
    double ecu = vis_eps(z1, Zmax, rho, umax), ecv = vis_eps(z1, Zmax, rho, vmax);
    double pl[5][4];
    for (int c = 0; c < 3; c++) {
        pl[0][c] = x0[c] - (U0 - ecu) * z0[c];
        pl[1][c] = (U1 + ecu) * z0[c] - x0[c];
        pl[2][c] = y0[c] - (V0 - ecv) * z0[c];
        pl[3][c] = (V1 + ecv) * z0[c] - y0[c];
        pl[4][c] = -z0[c];
    }
    for (int k = 0; k < 4; k++)
        pl[k][3] = -(pl[k][0] * c0[0] + pl[k][1] * c0[1] + pl[k][2] * c0[2]) + 1e-9;
    pl[4][3] = Zmax + (z0[0] * c0[0] + z0[1] * c0[1] + z0[2] * c0[2]) + 1e-9;
    double lam = (z1 + rho) / Zmin, nb[6];
    for (int c = 0; c < 3; c++) {
        double a = c0[c] + lam * (plo[c] - c0[c]), b = c0[c] + lam * (phi[c] - c0[c]);
        double lo = a < b ? a : b, hi = a < b ? b : a;
        if (c0[c] < lo) lo = c0[c];
        if (c0[c] > hi) hi = c0[c];
        nb[c] = lo - rho - 1e-6;
        nb[3 + c] = hi + rho + 1e-6;
    }
    long n_tri = vis_gather(A, pl, nb, &s->b[B_TRIS]);
    if (n_tri < 0) return -1;
    cnt->gathered += n_tri;
    const int32_t *tris = s->b[B_TRIS].p;
    int32_t *near = buf_get(&s->b[B_NEAR], (size_t)(n_tri + 1) * sizeof(int32_t));
    VisCheap *ch = buf_get(&s->b[B_PROJ], (size_t)(n_tri + 1) * sizeof(VisCheap));
    VisCls *cls = buf_get(&s->b[B_CLS], (size_t)(n_tri + 1) * sizeof(VisCls));
    if (!near || !ch || !cls) return -1;
    VIS_TICK(1);
    /* the triangles that hold points of the group: mark[2 t] = stamp, mark[2 t + 1] =
     * their index l in this group */
    int32_t *mark = buf_get(&s->b[B_MARK], (size_t)A->n_tri * 2 * sizeof(int32_t));
    if (!mark) return -1;
    if (s->stamp == 0 || s->stamp >= 0x3fffffff) {
        memset(mark, 0, (size_t)A->n_tri * 2 * sizeof(int32_t));
        s->stamp = 0;
    }
    int32_t stamp = ++s->stamp;
    long n_mark = 0;
    for (long j = 0; j < m; j++) {
        long t = g->tri[ids[j]];
        if (mark[2 * t] != stamp) {
            mark[2 * t] = stamp;
            mark[2 * t + 1] = (int32_t)n_mark++;
        }
    }
    /* every piece: project, raster its grown image into (cell, piece) pairs */
    long n_near = 0, n_proj = 0, n_pairs = 0;
    double lift = g->lift;
    for (long q = 0; q < n_tri; q++) {
        const VisPiece *pc = &A->piece[tris[q]];
        double w[3][3], z[3], zmin = INFINITY, zmax = -INFINITY;
        for (int k = 0; k < 3; k++) {
            for (int c = 0; c < 3; c++) w[k][c] = (double)pc->v[3 * k + c] - c0[c];
            z[k] = w[k][0] * z0[0] + w[k][1] * z0[1] + w[k][2] * z0[2];
            if (z[k] < zmin) zmin = z[k];
            if (z[k] > zmax) zmax = z[k];
        }
        if (zmin > Zmax + 1e-9) continue;          /* behind every point */
        if (zmin < z1) {
            near[n_near++] = pc->tri;
            continue;
        }
        double pu[3], pv[3];
        double ulo = INFINITY, uhi = -INFINITY, vlo = INFINITY, vhi = -INFINITY;
        for (int k = 0; k < 3; k++) {
            double iz = 1.0 / z[k];
            pu[k] = (w[k][0] * x0[0] + w[k][1] * x0[1] + w[k][2] * x0[2]) * iz;
            pv[k] = (w[k][0] * y0[0] + w[k][1] * y0[1] + w[k][2] * y0[2]) * iz;
            if (pu[k] < ulo) ulo = pu[k];
            if (pu[k] > uhi) uhi = pu[k];
            if (pv[k] < vlo) vlo = pv[k];
            if (pv[k] > vhi) vhi = pv[k];
        }
        /* growth: parallax, the rays' lift off the surface (a point of this piece starts
         * its ray up to lift + 1e-6 m off it), float32 rounding of the vertices */
        double pad = VIS_PAD + (1e-7 + lift + 1e-6) * (1.0 + um) / zmin;
        double eu = vis_eps(zmin, Zmax, rho, umax) + pad;
        double ev = vis_eps(zmin, Zmax, rho, vmax) + pad;
        if (uhi + eu < U0 || ulo - eu > U1 || vhi + ev < V0 || vlo - ev > V1) continue;
        long j0 = ifloor((vlo - ev - V0) * ihv), j1 = ifloor((vhi + ev - V0) * ihv);
        if (j0 < 0) j0 = 0;
        if (j1 > Gv - 1) j1 = Gv - 1;
        {
            /* tighter growth: only points of the cells the piece may cover matter, and
             * none of them lies deeper than the deepest of those cells */
            long i0 = ifloor((ulo - eu - U0) * ihu), i1 = ifloor((uhi + eu - U0) * ihu);
            if (i0 < 0) i0 = 0;
            if (i1 > Gu - 1) i1 = Gu - 1;
            float zl = -INFINITY;
            for (long j = j0; j <= j1; j++)
                for (long c = j * Gu + i0; c <= j * Gu + i1; c++)
                    if (zmx[c] > zl) zl = zmx[c];
            if (!(zl >= (float)zmin - (float)lift - 2e-6f)) continue;  /* all nearer */
            double zloc = (double)zl + 1e-6;
            if (zloc < Zmax) {
                eu = vis_eps(zmin, zloc, rho, umax) + pad;
                ev = vis_eps(zmin, zloc, rho, vmax) + pad;
                j0 = ifloor((vlo - ev - V0) * ihv);
                j1 = ifloor((vhi + ev - V0) * ihv);
                if (j0 < 0) j0 = 0;
                if (j1 > Gv - 1) j1 = Gv - 1;
            }
        }
        if (j0 > j1) continue;
        VisCheap *k = &ch[n_proj];
        k->piece = tris[q];
        k->tri = pc->tri;
        k->side = VIS_NOT_READY;          /* the rest when a point needs it (vis_fill) */
        VisCls *K = &cls[n_proj];
        memcpy(K->v, pc->v, sizeof K->v);
        memcpy(K->n, pc->n, sizeof K->n);
        K->d = pc->d;
        K->zmin = (float)zmin;
        K->zmax = (float)zmax;
        K->mplane = pc->mplane;
        K->tri = pc->tri;
        K->l = mark[2 * (long)pc->tri] == stamp ? mark[2 * (long)pc->tri + 1] : -1;
        K->box[0] = (float)(ulo - eu) - 1e-6f;
        K->box[1] = (float)(uhi + eu) + 1e-6f;
        K->box[2] = (float)(vlo - ev) - 1e-6f;
        K->box[3] = (float)(vhi + ev) + 1e-6f;
        /* cells whose points all lie nearer than the piece (its own points lie up to
         * lift nearer: they keep it in their cells, for the classification) */
        float zq = (float)(zmin - lift) - 2e-6f;
        int clip = j1 - j0 >= 2;          /* small pieces: their box is tight enough */
        int32_t *pr = buf_get(&s->b[B_PAIRS], (size_t)(n_pairs + (j1 - j0 + 1) * (Gu + 1)) * 2
                                               * sizeof(int32_t));
        if (!pr) return -1;
        for (long j = j0; j <= j1; j++) {
            double ul = ulo, uh = uhi;
            if (clip) {
                double b0 = j == 0 ? -INFINITY : V0 + (double)j * hv - ev;
                double b1 = j == Gv - 1 ? INFINITY : V0 + (double)(j + 1) * hv + ev;
                ul = INFINITY;
                uh = -INFINITY;
                for (int a = 0; a < 3; a++) {
                    if (pv[a] >= b0 && pv[a] <= b1) {
                        if (pu[a] < ul) ul = pu[a];
                        if (pu[a] > uh) uh = pu[a];
                    }
                    int l = (a + 1) % 3;
                    for (int eb = 0; eb < 2; eb++) {
                        double L = eb ? b1 : b0;
                        if ((pv[a] - L) * (pv[l] - L) < 0.0) {
                            double uu = pu[a] + (L - pv[a]) * (pu[l] - pu[a]) / (pv[l] - pv[a]);
                            if (uu < ul) ul = uu;
                            if (uu > uh) uh = uu;
                        }
                    }
                }
                if (ul > uh) continue;
            }
            long i0 = ifloor((ul - eu - U0) * ihu), i1 = ifloor((uh + eu - U0) * ihu);
            if (i0 < 0) i0 = 0;
            if (i1 > Gu - 1) i1 = Gu - 1;
            for (long c = j * Gu + i0; c <= j * Gu + i1; c++) {
                if (zmx[c] < zq) continue;        /* every point of the cell nearer */
                pr[2 * n_pairs] = (int32_t)c;
                pr[2 * n_pairs + 1] = (int32_t)n_proj;
                n_pairs++;
            }
        }
        n_proj++;
    }
    cnt->near += n_near;
    cnt->pieces += n_proj;
    if (n_near > VIS_MAX_NEAR) {
        for (long j = 0; j < m; j++) res[ids[j]] = 2;
        cnt->bad += m;
        return 0;
    }
    /* the pieces of every cell */
    const int32_t *pr = s->b[B_PAIRS].p;
    int32_t *tlist = buf_get(&s->b[B_TLIST], (size_t)(n_pairs + 1) * sizeof(int32_t));
    if (!tlist) return -1;
    memset(tstart, 0, (size_t)(nc + 1) * sizeof(int32_t));
    for (long k = 0; k < n_pairs; k++) tstart[pr[2 * k] + 1]++;
    for (long c = 0; c < nc; c++) tstart[c + 1] += tstart[c];
    for (long k = 0; k < n_pairs; k++) tlist[tstart[pr[2 * k]]++] = pr[2 * k + 1];
    for (long c = nc; c > 0; c--) tstart[c] = tstart[c - 1];
    tstart[0] = 0;
    VIS_TICK(2);
    /* per marked triangle: seen (a piece of it classified), and its dangerous pieces:
     * those that share a cell with one of its pieces, are not all deeper than it, have
     * images that may overlap, and reach above its plane by more than the camera rays'
     * lift minus the margins. A camera ray of a point on the triangle starts lift above
     * its plane and ends at a camera above it, so only its dangerous pieces can meet the
     * ray; a triangle without any ("clear") has all its points visible. */
    uint8_t *seen = buf_get(&s->b[B_SEEN], (size_t)n_mark + 1);
    int32_t *dstart = buf_get(&s->b[B_DSTART], (size_t)(n_mark + 2) * sizeof(int32_t));
    if (!seen || !dstart) return -1;
    memset(seen, 0, (size_t)n_mark);
    memset(dstart, 0, (size_t)(n_mark + 2) * sizeof(int32_t));
    long n_danger = 0;
    VisCls loc[64];
    for (long c = 0; c < nc; c++) {
        long t0 = tstart[c], nt = tstart[c + 1] - t0;
        if (nt == 0) continue;
        int any = 0;
        for (long t = 0; t < nt && !any; t++) any = cls[tlist[t0 + t]].l >= 0;
        if (!any) continue;
        int inl = nt <= 64;
        if (inl)
            for (long t = 0; t < nt; t++) loc[t] = cls[tlist[t0 + t]];
        for (long a = 0; a < nt; a++) {
            const VisCls *P = inl ? &loc[a] : &cls[tlist[t0 + a]];
            if (P->l < 0) continue;
            long l = P->l;
            seen[l] = 1;
            /* the rays of P's points start on the cameras' side of its plane (the face
             * test): orient the heights that way; when a camera of the group may lie near
             * the plane, every piece in front is dangerous. float32 planes: their
             * evaluation is within 1e-6 m (in the margins) */
            double fc = (double)P->n[0] * c0[0] + (double)P->n[1] * c0[1]
                        + (double)P->n[2] * c0[2] - (double)P->d;
            double lc = rho + (double)P->mplane + 1e-6;
            float sg = fc > lc ? 1.0f : (fc < -lc ? -1.0f : 0.0f);
            float floor_h = sg != 0.0f ? (float)lift - P->mplane - 2e-6f : -INFINITY;
            float zfar = P->zmax + (float)lift + 2e-6f;
            for (long b2 = 0; b2 < nt; b2++) {
                const VisCls *U = inl ? &loc[b2] : &cls[tlist[t0 + b2]];
                if (U->zmin > zfar || U->tri == P->tri || U->box[0] > P->box[1]
                    || U->box[1] < P->box[0] || U->box[2] > P->box[3]
                    || U->box[3] < P->box[2])
                    continue;              /* behind, or their images apart */
                float lim = floor_h - U->mplane;
                if (sg * (P->n[0] * U->v[0] + P->n[1] * U->v[1] + P->n[2] * U->v[2] - P->d)
                        < lim
                    && sg * (P->n[0] * U->v[3] + P->n[1] * U->v[4] + P->n[2] * U->v[5] - P->d)
                        < lim
                    && sg * (P->n[0] * U->v[6] + P->n[1] * U->v[7] + P->n[2] * U->v[8] - P->d)
                        < lim)
                    continue;              /* below the rays */
                int32_t *dp = buf_get(&s->b[B_DANGER], (size_t)(n_danger + 1) * 2
                                                        * sizeof(int32_t));
                if (!dp) return -1;
                dp[2 * n_danger] = (int32_t)l;
                dp[2 * n_danger + 1] = tlist[t0 + b2];
                n_danger++;
                dstart[l + 1]++;
            }
        }
    }
    for (long l = 0; l < n_mark; l++) dstart[l + 1] += dstart[l];
    int32_t *dlist = buf_get(&s->b[B_DLIST], (size_t)(n_danger + 1) * sizeof(int32_t));
    if (!dlist) return -1;
    {
        const int32_t *dp = s->b[B_DANGER].p;
        for (long k = 0; k < n_danger; k++) dlist[dstart[dp[2 * k]]++] = dp[2 * k + 1];
        for (long l = n_mark; l > 0; l--) dstart[l] = dstart[l - 1];
        dstart[0] = 0;
        /* each list once per piece (a piece shares several cells with a triangle) */
        long o = 0;
        for (long l = 0; l < n_mark; l++) {
            long a = dstart[l], b = dstart[l + 1];
            for (long i = a + 1; i < b; i++) {       /* insertion sort: short lists */
                int32_t x = dlist[i];
                long j = i;
                while (j > a && dlist[j - 1] > x) {
                    dlist[j] = dlist[j - 1];
                    j--;
                }
                dlist[j] = x;
            }
            dstart[l] = (int32_t)o;
            for (long i = a; i < b; i++)
                if (i == a || dlist[i] != dlist[i - 1]) dlist[o++] = dlist[i];
        }
        dstart[n_mark] = (int32_t)o;
    }
    VIS_TICK(3);
    /* every point: visible on a clear triangle, else against its triangle's dangerous
     * pieces and the triangles near the camera */
    long tests = 0, slow = 0, n_clear = 0;
    for (long j = 0; j < m; j++) {
        long i = ids[j];
        long t = g->tri[i];
        long l = mark[2 * t + 1];
        if (cell[j] < 0 || !seen[l]) {
            res[i] = 2;
            continue;
        }
        if (dstart[l] == dstart[l + 1] && n_near == 0) {
            res[i] = 1;
            n_clear++;
            continue;
        }
        float u = pf[3 * j], v = pf[3 * j + 1], z = pf[3 * j + 2];
        const float *x = g->st + 3 * i;
        int state = VS_FREE;
        for (long k = dstart[l]; k < dstart[l + 1]; k++) {
            VisCheap *K = &ch[dlist[k]];
            if (K->side == VIS_NOT_READY) vis_fill(K, &A->piece[K->piece], &view);
            tests++;
            if (!vis_cheap(K, u, v, z, x)) continue;
            int r3 = vis_exact(g, cam, i, K, &slow);
            if (r3 > state) {
                state = r3;
                if (state == VS_HIDDEN) break;
            }
        }
        for (long k = 0; k < n_near && state != VS_HIDDEN; k++) {
            const VisTri *T = &A->tri[near[k]];
            double P[3], E[3];
            vis_segment(g, cam, i, P, E);
            tests++;
            slow++;
            int r3 = vis_test(T, P, E, vis_side(T, c0, rho));
            if (r3 > state) state = r3;
        }
        res[i] = state == VS_FREE ? 1 : (state == VS_HIDDEN ? 0 : 2);
    }
    VIS_TICK(4);
    cnt->tests += tests;
    cnt->slow += slow;
    cnt->clear += n_clear;
    return 0;
#undef VIS_TICK
}

/* ------------------------------------------------------------- laser frames */
/* Outcome codes: number of nested filters passed (core/laser_backend.py MISS ... KEPT). */
enum { C_MISS = 0, C_OCCLUDER = 1, C_INCIDENCE = 2, C_BAND = 3, C_CAMERA = 4, C_KEPT = 5 };

typedef struct {
    float cos2_max_incidence;  /* cos(max_incidence)^2 */
    float standoff_min, standoff_max, standoff, accuracy;
    float surface_eps;         /* camera-ray origin offset along the normal (m) */
    float camera_tfar;         /* camera rays end at this fraction of the segment */
    int32_t measure_occluders; /* 1: points on occluder meshes count */
    int32_t check_cameras;     /* 0: no stereo test, 1: one Embree query per camera and
                                  point, 2: certified visibility (needs the accelerator) */
    int32_t validate;          /* with 2: also query Embree for every point and count the
                                  certain decisions it contradicts (the result is Embree's) */
    float group_spread;        /* with 2: largest camera travel within a group of frames (m) */
    float cell_scale;          /* with 2: grid cell, in median edges at the nearest point */
} ScanParams;

/* Statistics of one cs_scan call (int64 array of CS_N_STATS). */
enum {
    ST_TESTS = 0,       /* camera tests needed: facing points x 2 cameras */
    ST_VISIBLE,         /* certified visible */
    ST_HIDDEN,          /* certified hidden */
    ST_UNSURE,          /* left to Embree */
    ST_EMBREE,          /* Embree camera queries made */
    ST_MISMATCH,        /* validate: certain decisions that Embree contradicts */
    ST_GROUPS,          /* (camera, frame group) grids built */
    ST_GATHERED,        /* triangles gathered from the BVH, summed over grids */
    ST_PAIRS,           /* point-triangle tests */
    ST_SLOW,            /* ... of them past the plane test */
    ST_NEAR,            /* triangles nearer than half the points' depth */
    ST_NS_CAST,         /* wall time of the primary rays and filters (ns) */
    ST_NS_GRID,         /* ... of the certified visibility */
    ST_NS_EMBREE,       /* ... of the Embree queries it left */
    ST_CPU_POINTS,      /* thread CPU time (ns) of the certified test: the points' image */
    ST_CPU_GATHER,      /* ... the BVH gather of the pieces */
    ST_CPU_RASTER,      /* ... projection and raster of the pieces, cell lists */
    ST_CPU_CLASSIFY,    /* ... clear triangles and dangerous pieces */
    ST_CPU_TEST,        /* ... the points' tests */
    ST_PIECES,          /* pieces projected */
    ST_CPU_CAST,        /* thread CPU time (ns) of the primary rays and filters */
    ST_CPU_EMBREE,      /* ... of the camera queries made through Embree */
    ST_CLEAR,           /* camera tests decided by a clear triangle */
    CS_N_STATS = 32
};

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
    float *st;                 /* check_cameras 2: out (n, 3) camera-ray starts */
    int8_t *cand;              /* check_cameras 2: out (n,) 1 = facing both cameras */
    int32_t *tri;              /* check_cameras 2: out (n,) triangle hit (VisAccel index) */
    const VisAccel *vis;
    long camera_rays;          /* out: camera occlusion queries made */
    int64_t cpu;               /* out: thread CPU time (ns) */
} ScanJob;

/* Does nothing block the segment from st (a camera-ray start) to the camera centre? */
static int camera_visible(void *scene, const ScanParams *p, const float st[3],
                          const float cam[3], RTCArguments *args) {
    RTCRay r;
    set_ray(&r, st[0], st[1], st[2], cam[0] - st[0], cam[1] - st[1], cam[2] - st[2],
            p->camera_tfar);
    rtcOccluded1(scene, &r, args);
    return !(r.tfar < 0.0f);   /* Embree sets tfar = -inf on occlusion */
}

static void *scan_worker(void *arg) {
    ScanJob *j = arg;
    int64_t t0 = cpu_ns();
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
        if (j->cand) j->cand[i] = 0;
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
        if (p->check_cameras == 2) {     /* decided later, all points of a frame together */
            unsigned int gid = rh.hit.geomID;
            memcpy(j->st + 3 * i, st, sizeof st);
            j->cand[i] = (int8_t)(facing && gid < (unsigned int)j->vis->n_geom);
            j->tri[i] = j->cand[i] ? j->vis->remap[j->vis->goff[gid] + (long)rh.hit.primID]
                                   : 0;
            continue;
        }
        /* the second camera only when the first one sees the point */
        if (facing) {
            int seen = camera_visible(j->scene, p, st, cam[0], &args);
            j->camera_rays++;
            if (seen) {
                seen = camera_visible(j->scene, p, st, cam[1], &args);
                j->camera_rays++;
            }
            if (seen) j->code[i] = C_KEPT;
        }
    }
    j->cpu = cpu_ns() - t0;
    return NULL;
}

/* Certified visibility: work item w of a job is (camera w / n_groups, group w % n_groups). */
typedef struct {
    const VisShared *g;
    const int32_t *cand_ids;   /* facing rays sorted by frame */
    const long *group_off;     /* (n_groups + 1) offsets into cand_ids */
    const long *group_frames;  /* (n_groups + 1) first frame of each group */
    long n_groups, w0, w1;
    int8_t *res[2];
    VisScratch *scratch;
    VisCounts cnt;
    int failed;
} VisJob;

static void *vis_worker(void *arg) {
    VisJob *j = arg;
    memset(&j->cnt, 0, sizeof j->cnt);
    j->failed = 0;
    for (long w = j->w0; w < j->w1 && !j->failed; w++) {
        int cam = (int)(w / j->n_groups);
        long grp = w % j->n_groups;
        long a = j->group_off[grp], b = j->group_off[grp + 1];
        if (b > a
            && vis_group(j->g, cam, j->cand_ids + a, b - a, j->group_frames[grp],
                         j->group_frames[grp + 1], j->res[cam], j->scratch, &j->cnt) != 0)
            j->failed = 1;
    }
    return NULL;
}

/* Embree queries of the points the certificate left open (or of all, when validating). */
typedef struct {
    void *scene;
    const ScanParams *p;
    const float *st, *cams;
    const int32_t *frame;
    const int32_t *ids;
    long n_frames, a, b;
    int8_t *res[2];
    int8_t *code;
    long queries, mismatch;
    int64_t cpu;
} FinishJob;

static void *finish_worker(void *arg) {
    FinishJob *j = arg;
    int64_t t0 = cpu_ns();
    RTCArguments args;
    init_args(&args);
    for (long k = j->a; k < j->b; k++) {
        long i = j->ids[k];
        const float *st = j->st + 3 * i;
        const float *cam[2];
        for (int c = 0; c < 2; c++) cam[c] = j->cams + 3 * ((long)c * j->n_frames + j->frame[i]);
        int r[2] = {j->res[0][i], j->res[1][i]};
        if (j->p->validate) {
            for (int c = 0; c < 2; c++) {
                int e = camera_visible(j->scene, j->p, st, cam[c], &args);
                j->queries++;
                if (r[c] != 2 && r[c] != e) j->mismatch++;
                r[c] = e;
            }
        } else if (r[0] != 0 && r[1] != 0) {
            for (int c = 0; c < 2; c++)
                if (r[c] == 2 && r[1 - c] != 0) {
                    r[c] = camera_visible(j->scene, j->p, st, cam[c], &args);
                    j->queries++;
                }
        }
        if (r[0] == 1 && r[1] == 1) j->code[i] = C_KEPT;
    }
    j->cpu = cpu_ns() - t0;
    return NULL;
}

/* Cast and filter n primary rays of a batch of n_frames frames (see ScanJob for the
 * arrays; vis: the accelerator of cs_vis_new, needed by check_cameras 2; stats: NULL or
 * CS_N_STATS int64). Returns the number of camera occlusion queries made, -1 on bad
 * input, -2 when out of memory. */
long cs_scan(void *scene, void *vis, const ScanParams *params, long n, long n_frames,
             const float *dir, const float *origin, const int32_t *frame, const float *tmax,
             const float *dz, const float *eps, const float *cams, int8_t *code,
             float *points, float *intensity, float *normals, int64_t *stats,
             int n_threads) {
    if (n < 0 || n_frames < 0 || !params) return -1;
    if (params->check_cameras == 2 && !vis) return -1;
    if (stats) memset(stats, 0, CS_N_STATS * sizeof(int64_t));
    if (n == 0) return 0;
    int certify = params->check_cameras == 2;
    float *st = NULL;
    int8_t *cand = NULL, *res = NULL;
    int32_t *ids = NULL, *tri = NULL;
    long *foff = NULL;
    if (certify) {
        st = malloc((size_t)n * 3 * sizeof(float));
        cand = malloc((size_t)n);
        res = malloc((size_t)n * 2);
        ids = malloc((size_t)n * sizeof(int32_t));
        tri = malloc((size_t)n * sizeof(int32_t));
        foff = calloc((size_t)n_frames + 2, sizeof(long));
        if (!st || !cand || !res || !ids || !foff || !tri) {
            free(st); free(cand); free(res); free(ids); free(foff); free(tri);
            return -2;
        }
    }
    int64_t t0 = now_ns();
    ScanJob jobs[16];
    int nt = clamp_threads(n_threads, n, 2048);
    for (int k = 0; k < nt; k++) {
        ScanJob j = {scene, n * k / nt, n * (k + 1) / nt, params, dir, origin, frame, tmax,
                     dz, eps, cams, n_frames, code, points, intensity, normals, st, cand, tri,
                     vis, 0, 0};
        jobs[k] = j;
    }
    run_jobs(scan_worker, jobs, sizeof(ScanJob), nt);
    int64_t t1 = now_ns();
    if (stats) stats[ST_NS_CAST] = t1 - t0;
    long rays = 0;
    for (int k = 0; k < nt; k++) {
        rays += jobs[k].camera_rays;
        if (stats) stats[ST_CPU_CAST] += jobs[k].cpu;
    }
    if (!certify) {
        if (stats) stats[ST_EMBREE] = rays;
        return rays;
    }
    /* facing rays sorted by frame; frames grouped while their cameras stay close */
    long m = 0;
    for (long i = 0; i < n; i++)
        if (cand[i]) foff[frame[i] + 1]++;
    for (long f = 0; f < n_frames; f++) foff[f + 1] += foff[f];
    for (long i = 0; i < n; i++)
        if (cand[i]) {
            ids[foff[frame[i]]++] = (int32_t)i;
            m++;
        }
    for (long f = n_frames; f > 0; f--) foff[f] = foff[f - 1];
    foff[0] = 0;
    long *goff = malloc((size_t)(n_frames + 2) * sizeof(long));
    long *gfr = malloc((size_t)(n_frames + 2) * sizeof(long));
    if (!goff || !gfr) {
        free(goff); free(gfr); free(st); free(cand); free(res); free(ids); free(foff); free(tri);
        return -2;
    }
    long ng = 0, f = 0;
    double spread = params->group_spread > 0.0f ? params->group_spread : 0.0;
    while (f < n_frames) {
        long f0 = f;
        double lo[3], hi[3];
        for (int c = 0; c < 3; c++) lo[c] = hi[c] = cams[3 * f0 + c];
        for (; f < n_frames; f++) {
            double nlo[3], nhi[3], diag = 0.0;
            for (int c = 0; c < 3; c++) {
                nlo[c] = lo[c];
                nhi[c] = hi[c];
                for (int cm = 0; cm < 2; cm++) {
                    double x = cams[3 * (cm * n_frames + f) + c] - cams[3 * (cm * n_frames + f0) + c]
                               + cams[3 * f0 + c];
                    if (x < nlo[c]) nlo[c] = x;
                    if (x > nhi[c]) nhi[c] = x;
                }
                diag += (nhi[c] - nlo[c]) * (nhi[c] - nlo[c]);
            }
            if (f > f0 && sqrt(diag) > 2.0 * spread) break;
            memcpy(lo, nlo, sizeof lo);
            memcpy(hi, nhi, sizeof hi);
        }
        gfr[ng] = f0;
        goff[ng] = foff[f0];
        ng++;
    }
    gfr[ng] = n_frames;
    goff[ng] = foff[n_frames];
    memset(res, 1, (size_t)n * 2);
    VisShared g = {vis, st, cams, frame, tri, n_frames,
                   params->cell_scale > 0.0f ? params->cell_scale : 1.0,
                   (double)params->surface_eps};
    VisJob vj[VIS_WORKERS];
    long n_items = 2 * ng;
    int nv = n_threads < 1 ? 1 : (n_threads > VIS_WORKERS ? VIS_WORKERS : n_threads);
    if (nv > n_items) nv = (int)n_items;
    /* the accelerator's scratch buffers, unless another call is using them */
    VisAccel *A = vis;
    int own = pthread_mutex_trylock(&A->lock) == 0;
    VisScratch *scr = own ? A->scratch : calloc(VIS_WORKERS, sizeof(VisScratch));
    if (!scr) {
        free(goff); free(gfr); free(st); free(cand); free(res); free(ids); free(foff); free(tri);
        return -2;
    }
    for (int k = 0; k < nv; k++) {
        VisJob j = {&g, ids, goff, gfr, ng, n_items * k / nv, n_items * (k + 1) / nv,
                    {res, res + n}, scr + k, {0, 0, 0, 0, 0, 0, 0, 0, {0}}, 0};
        vj[k] = j;
    }
    run_jobs(vis_worker, vj, sizeof(VisJob), nv);
    if (own) {
        pthread_mutex_unlock(&A->lock);
    } else {
        for (int k = 0; k < VIS_WORKERS; k++) vis_scratch_free(&scr[k]);
        free(scr);
    }
    int64_t t2 = now_ns();
    if (stats) stats[ST_NS_GRID] = t2 - t1;
    int failed = 0;
    VisCounts tot;
    memset(&tot, 0, sizeof tot);
    for (int k = 0; k < nv; k++) {
        failed |= vj[k].failed;
        tot.tests += vj[k].cnt.tests;
        tot.slow += vj[k].cnt.slow;
        tot.gathered += vj[k].cnt.gathered;
        tot.near += vj[k].cnt.near;
        tot.groups += vj[k].cnt.groups;
        tot.pieces += vj[k].cnt.pieces;
        tot.clear += vj[k].cnt.clear;
        for (int c = 0; c < 5; c++) tot.cpu[c] += vj[k].cnt.cpu[c];
    }
    if (failed) {
        free(goff); free(gfr); free(st); free(cand); free(res); free(ids); free(foff); free(tri);
        return -2;
    }
    if (stats) {
        stats[ST_TESTS] = 2 * m;
        for (long k = 0; k < m; k++)
            for (int c = 0; c < 2; c++) {
                int r = res[c * n + ids[k]];
                stats[r == 1 ? ST_VISIBLE : (r == 0 ? ST_HIDDEN : ST_UNSURE)]++;
            }
        stats[ST_GROUPS] = tot.groups;
        stats[ST_GATHERED] = tot.gathered;
        stats[ST_PAIRS] = tot.tests;
        stats[ST_SLOW] = tot.slow;
        stats[ST_NEAR] = tot.near;
        stats[ST_PIECES] = tot.pieces;
        stats[ST_CLEAR] = tot.clear;
        for (int c = 0; c < 5; c++) stats[ST_CPU_POINTS + c] = tot.cpu[c];
    }
    FinishJob fj[16];
    int nf = clamp_threads(n_threads, m, 256);
    for (int k = 0; k < nf; k++) {
        FinishJob j = {scene, params, st, cams, frame, ids, n_frames, m * k / nf,
                       m * (k + 1) / nf, {res, res + n}, code, 0, 0, 0};
        fj[k] = j;
    }
    run_jobs(finish_worker, fj, sizeof(FinishJob), nf);
    long mism = 0;
    for (int k = 0; k < nf; k++) {
        rays += fj[k].queries;
        mism += fj[k].mismatch;
        if (stats) stats[ST_CPU_EMBREE] += fj[k].cpu;
    }
    if (stats) {
        stats[ST_EMBREE] = rays;
        stats[ST_MISMATCH] = mism;
        stats[ST_NS_EMBREE] = now_ns() - t2;
    }
    free(goff); free(gfr); free(st); free(cand); free(res); free(ids); free(foff); free(tri);
    return rays;
}
