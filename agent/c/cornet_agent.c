/* `cornet_c_agent`: one cornet agent as a C program on zenoh-pico, what `cornet agent` does
 * (agent/process.py, agent/node.py, agent/neighbours.py, agent/loop.py; docs/runtime.md):
 *
 *   - subscribers (clock, liveliness of the fleet with history, this agent's ASSIGN) first,
 *     the liveliness token @cornet_lv/<fleet>/agent/<id> last;
 *   - the bundle check: the coordinator's bundle of this agent (queryable) must have the
 *     SHA-256 compiled into the kernel, else exit 2 naming both hashes;
 *   - ASSIGN: assignments kept pending until their step; a subscriber to each neighbour's
 *     output and an edge token per (neighbour, switch step) as in the Python agent, on the
 *     key's slot s mod CORNET_EDGE_SLOTS (shared/edge_slots.py);
 *   - lockstep: CLOCK grant, neighbour values of exactly step m = k - delay, a dead or silent
 *     neighbour an absent edge after --timeout; rejoin (after a pause, or --rejoin);
 *     realtime: absolute deadlines t0 + k dt, overruns skipped with the model predicted;
 *     realtime, samples over liveliness (shared/neighbour_rules.py): a node believed dead
 *     that sends a later step is alive again, a live neighbour silent CORNET_QUIET_STEPS steps
 *     is subscribed to anew (counted: revived, resubscribed);
 *   - OUT per step, telemetry in batches (TELEM_AGENT rows), PROGRESS with the counters and
 *     the confirmed out-edges, REPORT until "stop".
 *
 * Zenoh callbacks only queue into a fixed inbox; this thread handles it. No allocation on the
 * step path: every table has a compile-time bound (CORNET_NMAX neighbours, RING_MAX slots).
 *
 *   cornet_c_agent --id I [--fleet F] [--run-mode lockstep|realtime] [-m client|peer]
 *                  [-e ENDPOINT]... [-l ENDPOINT]... [--no-multicast-scouting] [--wait S] [--rejoin]
 *                  [--priority P]
 *
 * --priority P (realtime runs, 1..99): the process under SCHED_FIFO at priority P, so that the
 * fixed-rate loop and zenoh-pico's thread preempt the machine's ordinary processes (needs
 * CAP_SYS_NICE or an rtprio limit; refused: one warning, run as before).
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <zenoh-pico.h>

#include "cornet_kernel.h"
#include "cornet_sha256.h"
#include "cornet_wire.h"

#define RING_MAX 512            /* slots of a neighbour ring (the start message's "ring") */
#define MIN_RING 8
#define MAX_PENDING 32          /* assignments announced and not yet in force */
#define MAX_NODES 256           /* dead / rejoining nodes remembered */
#define MAX_TOKENS 256          /* edge tokens held (neighbour, slot) */
#define MAX_EDGES 256           /* out-edge keys (dst, slot) seen, with their PUT counts */
#ifndef CORNET_EDGE_SLOTS
#error "cornet_kernel.h must define CORNET_EDGE_SLOTS (regenerate it: cornet codegen)"
#endif
#define SLOT_BYTES 1024         /* an inbox item's payload at most */
#define TEL_BATCH 16            /* shared/wire.py TELEMETRY_BATCH */
#define NEVER ((int64_t)1 << 62)
#define PROGRESS_EVERY 0.02
#define GRANT_TIMEOUTS 3
#define EXIT_NONFINITE 4

enum { T_OUT, T_ASSIGN, T_CLOCK, T_LV };

/* ------------------------------------------------------------------ options */
static struct {
    int id;
    const char *fleet, *mode, *run_mode;
    const char *connect[8], *listen[8];
    int nconnect, nlisten, no_multicast, rejoin;
    double wait;
    int priority;
} opt = {0, "default", "client", "lockstep", {0}, {0}, 0, 0, 0, 0, 30.0, 0};

/* ------------------------------------------------------------------ time */
static double mono(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static double wall(void)
{
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* ------------------------------------------------------------------ inbox */
/* One FIFO of bytes: items [header, payload] back to back, so that a burst of small samples
 * (an OUT is ~40 bytes) does not take a fixed slot each; the memory touched is the FIFO's. */
typedef struct { int32_t tag, put, src; uint32_t len, size; } item_hdr;   /* size: the item's bytes in the FIFO */
typedef struct { int tag, put; int32_t src; uint32_t len; uint8_t data[SLOT_BYTES]; } item_t;
#define FIFO_BYTES (64 * 1024)
#define WRAP_TAG (-1)
static uint8_t fifo[FIFO_BYTES];
static size_t f_head, f_tail, f_used;       /* read at head, write at tail; bytes in use */
static pthread_mutex_t ib_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t ib_cv;
static long long ib_full, ib_oversize;   /* dropped before decoding: counted */

static void enqueue(int tag, int32_t src, int put, const z_loaned_bytes_t *payload, const char *key, size_t keylen)
{
    size_t n = payload ? z_bytes_len(payload) : keylen;
    pthread_mutex_lock(&ib_mu);
    if (n > SLOT_BYTES) {
        ib_oversize++;
        pthread_mutex_unlock(&ib_mu);
        return;
    }
    size_t need_ = (sizeof(item_hdr) + n + 7) & ~(size_t)7;
    size_t at = f_tail, waste = 0;
    if (FIFO_BYTES - at < need_) {          /* no room before the end: wrap to 0 */
        waste = FIFO_BYTES - at;
        at = 0;
    }
    if (f_used + waste + need_ > FIFO_BYTES) {
        ib_full++;
        pthread_mutex_unlock(&ib_mu);
        return;
    }
    if (waste) {
        if (waste >= sizeof(item_hdr)) {
            item_hdr w = {WRAP_TAG, 0, 0, 0, 0};
            memcpy(fifo + f_tail, &w, sizeof w);
        }
        f_used += waste;
    }
    item_hdr h = {tag, put, src, (uint32_t)n, (uint32_t)need_};
    memcpy(fifo + at, &h, sizeof h);
    if (payload) {
        z_bytes_reader_t r = z_bytes_get_reader(payload);
        h.len = (uint32_t)z_bytes_reader_read(&r, fifo + at + sizeof h, n);
        memcpy(fifo + at, &h, sizeof h);
    } else {
        memcpy(fifo + at + sizeof h, key, n);
    }
    f_tail = at + need_;
    if (f_tail == FIFO_BYTES)
        f_tail = 0;
    f_used += need_;
    pthread_cond_signal(&ib_cv);
    pthread_mutex_unlock(&ib_mu);
}

/* the next item into *it (caller holds the lock); 0 if none */
static int dequeue(item_t *it)
{
    while (f_used) {
        if (FIFO_BYTES - f_head < sizeof(item_hdr)) {      /* a tail too short for a header */
            f_used -= FIFO_BYTES - f_head;
            f_head = 0;
            continue;
        }
        item_hdr h;
        memcpy(&h, fifo + f_head, sizeof h);
        if (h.tag == WRAP_TAG) {
            f_used -= FIFO_BYTES - f_head;
            f_head = 0;
            continue;
        }
        size_t need_ = h.size;
        it->tag = h.tag;
        it->put = h.put;
        it->src = h.src;
        it->len = h.len;
        memcpy(it->data, fifo + f_head + sizeof h, h.len);
        f_head += need_;
        if (f_head == FIFO_BYTES)
            f_head = 0;
        f_used -= need_;
        return 1;
    }
    return 0;
}

static void on_sample_out(z_loaned_sample_t *s, void *ctx)
{
    enqueue(T_OUT, (int32_t)(intptr_t)ctx, 1, z_sample_payload(s), NULL, 0);
}

static void on_sample_assign(z_loaned_sample_t *s, void *ctx)
{
    (void)ctx;
    enqueue(T_ASSIGN, opt.id, 1, z_sample_payload(s), NULL, 0);
}

static void on_sample_clock(z_loaned_sample_t *s, void *ctx)
{
    (void)ctx;
    enqueue(T_CLOCK, 0, 1, z_sample_payload(s), NULL, 0);
}

static void on_sample_lv(z_loaned_sample_t *s, void *ctx)
{
    (void)ctx;
    z_view_string_t ks;
    z_keyexpr_as_view_string(z_sample_keyexpr(s), &ks);
    enqueue(T_LV, 0, z_sample_kind(s) == Z_SAMPLE_KIND_PUT, NULL, z_string_data(z_loan(ks)),
            z_string_len(z_loan(ks)));
}

/* ------------------------------------------------------------------ zenoh */
static z_owned_session_t session;
static int session_open;

/* Leave with `code`: the session closed first (its background task stopped), so that nothing
 * runs while the process's memory is torn down; the liveliness token goes with it. */
static void die(int code)
{
    fflush(stderr);
    if (session_open)
        z_close(z_loan_mut(session), NULL);
    _exit(code);
}
static z_owned_publisher_t pub_out, pub_tel, pub_progress;
static z_owned_subscriber_t sub_clock, sub_lv, sub_assign;
static z_owned_liveliness_token_t alive_token;
static char key_root[160], lv_root[160];

static void put(const z_loaned_publisher_t *p, const uint8_t *data, size_t len)
{
    z_owned_bytes_t b;
    z_bytes_copy_from_buf(&b, data, len);
    z_publisher_put(p, z_move(b), NULL);
}

static int declare_pub(z_owned_publisher_t *p, const char *key, int block)
{
    z_view_keyexpr_t ke;
    if (z_view_keyexpr_from_str(&ke, key) < 0)
        return -1;
    z_publisher_options_t o;
    z_publisher_options_default(&o);
    o.congestion_control = block ? Z_CONGESTION_CONTROL_BLOCK : Z_CONGESTION_CONTROL_DROP;
    o.is_express = !block;
    return z_declare_publisher(z_loan(session), p, z_loan(ke), &o);
}

static int declare_sub(z_owned_subscriber_t *s, const char *key, void (*cb)(z_loaned_sample_t *, void *), void *ctx)
{
    z_view_keyexpr_t ke;
    if (z_view_keyexpr_from_str(&ke, key) < 0)
        return -1;
    z_owned_closure_sample_t c;
    z_closure(&c, cb, NULL, ctx);
    return z_declare_subscriber(z_loan(session), s, z_loan(ke), z_move(c), NULL);
}

/* ------------------------------------------------------------------ counters (agent/counters.py) */
static struct {
    long long received, stale, late, overruns, timeouts, absent_dead, rejoins, held, plant_lost, revived, resubscribed;
    long long invalid[CW_NREASONS];
} c;

static void bad(int reason) { c.invalid[reason]++; }

/* ------------------------------------------------------------------ node state (agent/node.py) */
static int64_t grant = -1, done = -1, rejoin_to = -1, horizon = -1;
static int started, stopped, coordinator_alive, lockstep = 1;
static struct { int64_t steps, ring, stale; double timeout, dt, t0, linger; int has_t0; } info;
/* edge tokens naming this agent as source (shared/edge_slots.py EdgeSightings) */
static struct { int64_t dst, slot, puts; int present; } out_edges[MAX_EDGES];
static int n_out_edges;
static int64_t edge_epoch;

/* ------------------------------------------------------------------ neighbour table (agent/neighbours.py) */
typedef struct {
    int32_t src;
    int used, subscribed;
    int64_t first_needed;
    int64_t newest;                    /* the newest step stored */
    int64_t since;                     /* realtime: step of the last (re)subscription */
    z_owned_subscriber_t sub;
    int64_t steps[RING_MAX];
    double vals[RING_MAX][CORNET_DIM(CORNET_P2)];
} ring_t;

typedef struct { int32_t j; double a; } edge_t;
typedef struct { int64_t s; int n; edge_t e[CORNET_NMAX]; } assignment_t;

static ring_t rings[CORNET_NMAX];
static int64_t H;                     /* ring length (0 before the start message) */
static int64_t lo;                    /* lowest step still accepted */
static assignment_t pending[MAX_PENDING];
static int n_pending;
static assignment_t cur;
static ring_t *cur_rings[CORNET_NMAX];
static int32_t dead[MAX_NODES];
static int64_t dead_at[MAX_NODES];     /* its newest step when it was lost (shared/neighbour_rules.py revives) */
static int n_dead;
static int32_t absent_node[MAX_NODES];
static int64_t absent_J[MAX_NODES];
static int n_absent;
static int64_t joined;
static double weights[CORNET_NMAX], r_nb[CORNET_NMAX * CORNET_DIM(CORNET_P2)];
static struct { int32_t j; int64_t s; z_owned_liveliness_token_t tok; } tokens[MAX_TOKENS];
static int n_tokens;
/* realtime: own value by step (record_own), which step the kernel's own slot holds */
static int64_t own_steps[RING_MAX];
static double own_vals[RING_MAX][CORNET_DIM(CORNET_P2)];
static int64_t own_slot_step = -1;

static ring_t *ring_of(int32_t j)
{
    for (int i = 0; i < CORNET_NMAX; i++)
        if (rings[i].used && rings[i].src == j)
            return &rings[i];
    return NULL;
}

static int is_dead(int32_t j)
{
    for (int i = 0; i < n_dead; i++)
        if (dead[i] == j)
            return 1;
    return 0;
}

static ring_t *ring_of(int32_t j);

static void set_dead(int32_t j, int d)
{
    for (int i = 0; i < n_dead; i++)
        if (dead[i] == j) {
            if (!d) {
                n_dead--;
                dead[i] = dead[n_dead];
                dead_at[i] = dead_at[n_dead];
            }
            return;
        }
    if (d && n_dead < MAX_NODES) {
        ring_t *r = ring_of(j);
        dead_at[n_dead] = r == NULL ? -1 : r->newest;
        dead[n_dead++] = j;
    }
}

static int64_t dead_since(int32_t j)
{
    for (int i = 0; i < n_dead; i++)
        if (dead[i] == j)
            return dead_at[i];
    return -1;
}

static int64_t absent_before(int32_t j)
{
    for (int i = 0; i < n_absent; i++)
        if (absent_node[i] == j)
            return absent_J[i];
    return 0;
}

static int has(const ring_t *r, int64_t k) { return r->steps[k % H] == k; }

static void ring_clear(ring_t *r)
{
    for (int i = 0; i < RING_MAX; i++)     /* every slot: a ring made before the start uses MIN_RING */
        r->steps[i] = -1;
}

static void subscribe(ring_t *r)
{
    char key[256];
    if (r->src == 0)
        snprintf(key, sizeof key, "%s/leader/out", key_root);
    else
        snprintf(key, sizeof key, "%s/agent/%d/out", key_root, (int)r->src);
    if (declare_sub(&r->sub, key, on_sample_out, (void *)(intptr_t)r->src) < 0)
        fprintf(stderr, "cornet_c_agent %d: cannot subscribe to %s\n", opt.id, key);
    r->subscribed = 1;
}

static void unsubscribe(ring_t *r)
{
    z_drop(z_move(r->sub));
    r->subscribed = 0;
}

static int64_t edge_slot(int64_t s) { return s % CORNET_EDGE_SLOTS; }

/* one token per (source, slot): one still held on the slot (a pending switch s - R, or s
 * announced again) is declared anew, a new PUT (agent/process.py _confirm) */
static void confirm(int32_t j, int64_t s)
{
    int at = n_tokens;
    for (int i = 0; i < n_tokens; i++)
        if (tokens[i].j == j && edge_slot(tokens[i].s) == edge_slot(s)) {
            z_liveliness_undeclare_token(z_move(tokens[i].tok));
            at = i;
            break;
        }
    if (at == MAX_TOKENS)
        return;
    char key[256];
    snprintf(key, sizeof key, "%s/edge/%d/%d/%lld", lv_root, (int)j, opt.id, (long long)edge_slot(s));
    z_view_keyexpr_t ke;
    z_view_keyexpr_from_str(&ke, key);
    if (z_liveliness_declare_token(z_loan(session), &tokens[at].tok, z_loan(ke), NULL) == 0) {
        tokens[at].j = j;
        tokens[at].s = s;
        if (at == n_tokens)
            n_tokens++;
    } else if (at < n_tokens) {
        tokens[at] = tokens[--n_tokens];
    }
}

static void release(int32_t j, int64_t s)
{
    for (int i = 0; i < n_tokens; i++)
        if (tokens[i].j == j && tokens[i].s == s) {
            z_liveliness_undeclare_token(z_move(tokens[i].tok));
            tokens[i] = tokens[--n_tokens];
            return;
        }
}

static void need(int32_t j, int64_t s)
{
    ring_t *r = ring_of(j);
    if (r != NULL && r->subscribed)
        return;
    if (r == NULL) {
        for (int i = 0; i < CORNET_NMAX && r == NULL; i++)
            if (!rings[i].used)
                r = &rings[i];
        if (r == NULL)
            return;              /* bounded by announce: at most CORNET_NMAX sources */
        r->used = 1;
        r->src = j;
        r->newest = -1;
        ring_clear(r);
    }
    r->first_needed = r->since = s;
    subscribe(r);
}

static int announce(int64_t s, const assignment_t *a)
{
    for (int i = 0; i < n_pending; i++)
        if (pending[i].s == s) {      /* a repeat: the pending switch's tokens anew (agent/neighbours.py) */
            for (int e = 0; e < pending[i].n; e++)
                confirm(pending[i].e[e].j, s);
            return 0;
        }
    if (a->n > CORNET_NMAX || n_pending == MAX_PENDING)
        return 0;
    int at = n_pending;
    while (at > 0 && pending[at - 1].s > s) {
        pending[at] = pending[at - 1];
        at--;
    }
    pending[at] = *a;
    pending[at].s = s;
    n_pending++;
    for (int i = 0; i < a->n; i++) {
        need(a->e[i].j, s);
        confirm(a->e[i].j, s);
    }
    return 1;
}

static int in_assignment(const assignment_t *a, int32_t j)
{
    for (int i = 0; i < a->n; i++)
        if (a->e[i].j == j)
            return 1;
    return 0;
}

static void apply_assignments(int64_t m)
{
    int changed = 0;
    while (n_pending && pending[0].s <= m) {
        cur = pending[0];
        for (int i = 1; i < n_pending; i++)
            pending[i - 1] = pending[i];
        n_pending--;
        for (int i = 0; i < cur.n; i++) {
            cur_rings[i] = ring_of(cur.e[i].j);
            release(cur.e[i].j, cur.s);
        }
        changed = 1;
    }
    if (!changed)
        return;
    for (int i = 0; i < CORNET_NMAX; i++) {
        ring_t *r = &rings[i];
        if (!r->used || !r->subscribed)
            continue;
        int needed = in_assignment(&cur, r->src);
        int64_t first = NEVER;
        for (int p = 0; p < n_pending; p++)
            if (in_assignment(&pending[p], r->src)) {
                needed = 1;
                if (pending[p].s < first)
                    first = pending[p].s;
            }
        if (!needed) {
            unsubscribe(r);
            r->first_needed = NEVER;
        } else if (!in_assignment(&cur, r->src)) {
            r->first_needed = first;
        }
    }
}

static void on_rejoin(int32_t nid, int64_t J)
{
    int i;
    for (i = 0; i < n_absent; i++)
        if (absent_node[i] == nid)
            break;
    if (i == n_absent && n_absent < MAX_NODES)
        absent_node[n_absent++] = nid;
    if (i < MAX_NODES)
        absent_J[i] = J;
    set_dead(nid, 0);
    ring_t *r = ring_of(nid);
    if (r != NULL && r->since < J)
        r->since = J;                  /* nothing new is due from it before J */
    if (r != NULL && r->first_needed < J)
        r->first_needed = J;
}

static int missing(int64_t m)
{
    for (int i = 0; i < cur.n; i++) {
        ring_t *r = cur_rings[i];
        int32_t j = cur.e[i].j;
        if (r != NULL && !has(r, m) && !is_dead(j) && m >= absent_before(j))
            return 1;
    }
    return 0;
}

static int admissible(int count)
{
    double d = 0.0;
    for (int i = 0; i < count; i++)
        d += weights[i];
    if (count == cur.n || cornet_prepared(d))
        return count;
    c.stale += count;
    return 0;
}

static int take_lockstep(int64_t m)
{
    int count = 0;
    for (int i = 0; i < cur.n; i++) {
        ring_t *r = cur_rings[i];
        int32_t j = cur.e[i].j;
        if (r != NULL && has(r, m)) {
            weights[count] = cur.e[i].a;
            memcpy(&r_nb[count * CORNET_P2], r->vals[m % H], sizeof(double) * CORNET_P2);
            count++;
        } else {
            c.stale++;
            if (is_dead(j) || m < absent_before(j))
                c.absent_dead++;
        }
    }
    return admissible(count);
}

static int take_realtime(int64_t m, int64_t stale)
{
    const double *own_used = own_slot_step >= 0 ? own_vals[own_slot_step % H] : NULL;
    int count = 0;
    for (int i = 0; i < cur.n; i++) {
        ring_t *r = cur_rings[i];
        int32_t j = cur.e[i].j;
        int used = 0;
        if (r != NULL && !is_dead(j) && own_used != NULL) {
            for (int64_t mm = m; mm >= m - stale; mm--) {
                if (mm < 0)
                    break;
                if (has(r, mm) && own_steps[mm % H] == mm) {
                    const double *v = r->vals[mm % H];
                    double *dst = &r_nb[count * CORNET_P2];
                    for (int q = 0; q < CORNET_P2; q++)
                        dst[q] = mm == own_slot_step ? v[q] : (v[q] - own_vals[mm % H][q]) + own_used[q];
                    weights[count] = cur.e[i].a;
                    count++;
                    used = 1;
                    if (mm != m)
                        c.late++;
                    break;
                }
            }
        }
        if (!used) {
            c.stale++;
            if (is_dead(j))
                c.absent_dead++;
            else if (r != NULL && m - (r->newest > r->since ? r->newest : r->since) > CORNET_QUIET_STEPS) {
                r->since = m;          /* shared/neighbour_rules.py resubscribe_due */
                c.resubscribed++;
                unsubscribe(r);
                subscribe(r);
            }
        }
    }
    return admissible(count);
}

/* an OUT sample from src: shared/wire.py decode_out, then NeighbourTable._store */
static cw_doc doc;

static void receive(int32_t src, const uint8_t *data, size_t len)
{
    ring_t *r = ring_of(src);
    if (r == NULL)
        return;
    double yv[CORNET_DIM(CORNET_P2)];
    int64_t k;
    int reason = cw_decode_out(&doc, data, len, src, CORNET_P2, yv, &k);
    if (reason >= 0) {
        bad(reason);
        return;
    }
    if (k < lo) {
        if (k >= r->first_needed)
            bad(CW_R_OLD_STEP);
        return;
    }
    if (k >= lo + (H ? H : MIN_RING)) { bad(CW_R_AHEAD); return; }
    int64_t hh = H ? H : MIN_RING, slot = k % hh;
    if (r->steps[slot] == k) { bad(CW_R_DUPLICATE); return; }
    r->steps[slot] = k;
    memcpy(r->vals[slot], yv, sizeof(double) * CORNET_P2);
    if (k > r->newest)
        r->newest = k;
    c.received++;
    if (!lockstep && n_dead && is_dead(src) && k > dead_since(src)) {
        set_dead(src, 0);              /* shared/neighbour_rules.py revives */
        c.revived++;
    }
}

static void on_assign(const uint8_t *data, size_t len)
{
    uint32_t f[8];
    int nf, reason, ok;
    if (cw_parse(&doc, data, len) < 0) { bad(CW_R_DECODE); return; }
    if (cw_header(&doc, &reason, f, &nf) < 0) { bad(reason); return; }
    if (doc.n[f[1]].v.i != CW_ASSIGN) { bad(CW_R_KIND); return; }
    const cw_node *snd = &doc.n[f[2]];
    if (snd->type != CW_INT || snd->v.i != -1) { bad(CW_R_SENDER); return; }
    const cw_node *g = &doc.n[f[4]], *nb = &doc.n[f[5]];
    if (g->type != CW_STR || nb->type != CW_ARRAY) { bad(CW_R_DECODE); return; }
    static assignment_t a;
    a.n = 0;
    uint32_t i = cw_first(f[5]);
    for (uint32_t e = 0; e < nb->len; e++) {
        const cw_node *x = &doc.n[i];
        if (x->type != CW_ARRAY || x->len != 2) { bad(CW_R_DECODE); return; }
        const cw_node *j = &doc.n[cw_first(i)], *w = &doc.n[j->next];
        int64_t jv = cw_int(j, &ok);
        double wv = w->type == CW_FLOAT ? w->v.f : w->type == CW_INT ? (double)w->v.i
                  : w->type == CW_UINT ? (double)w->v.u : NAN;
        if (!cw_is_int(j) || !isfinite(wv) || !(wv > 0)) { bad(CW_R_DECODE); return; }
        if (a.n < CORNET_NMAX && ok && jv >= INT32_MIN && jv <= INT32_MAX) {
            a.e[a.n].j = (int32_t)jv;
            a.e[a.n].a = wv;
        }
        a.n++;           /* more than the table holds: refused by announce */
        i = x->next;
    }
    if (a.n > CORNET_NMAX)
        return;
    announce(doc.n[f[3]].v.i, &a);
}

static double number(uint32_t i, int *ok)
{
    const cw_node *x = &doc.n[i];
    *ok = i != 0 && (x->type == CW_FLOAT || x->type == CW_INT);
    return !*ok ? 0.0 : x->type == CW_FLOAT ? x->v.f : (double)x->v.i;
}

static int take_start_info(uint32_t map)
{
    int ok1, ok2, ok3, ok4;
    info.steps = (int64_t)number(cw_map_get(&doc, map, "steps"), &ok1);
    info.timeout = number(cw_map_get(&doc, map, "timeout"), &ok2);
    info.ring = (int64_t)number(cw_map_get(&doc, map, "ring"), &ok3);
    info.dt = number(cw_map_get(&doc, map, "dt"), &ok4);
    if (!(ok1 && ok2 && ok3 && ok4))
        return -1;
    int ok;
    info.stale = (int64_t)number(cw_map_get(&doc, map, "stale"), &ok);
    info.t0 = number(cw_map_get(&doc, map, "t0"), &info.has_t0);
    info.linger = number(cw_map_get(&doc, map, "linger"), &ok);
    if (!ok)
        info.linger = 10.0;
    uint32_t mode = cw_map_get(&doc, map, "mode");
    if (mode && !cw_str_eq(&doc.n[mode], opt.run_mode)) {
        fprintf(stderr, "cornet_c_agent %d: error: the coordinator runs another mode than this agent (%s)\n",
                opt.id, opt.run_mode);
        die(2);
    }
    return 0;
}

static void on_clock(const uint8_t *data, size_t len)
{
    uint32_t f[8];
    int nf, reason;
    if (cw_parse(&doc, data, len) < 0) { bad(CW_R_DECODE); return; }
    if (cw_header(&doc, &reason, f, &nf) < 0) { bad(reason); return; }
    if (doc.n[f[1]].v.i != CW_CLOCK) { bad(CW_R_KIND); return; }
    const cw_node *snd = &doc.n[f[2]];
    if (snd->type != CW_INT || snd->v.i != -1) { bad(CW_R_SENDER); return; }
    int64_t step = doc.n[f[3]].v.i;
    const cw_node *cmd = &doc.n[f[4]];
    uint32_t arg = f[5];
    if (cw_str_eq(cmd, "grant")) {
        if (step > grant)
            grant = step;
    } else if (cw_str_eq(cmd, "start") && doc.n[arg].type == CW_MAP && !started) {
        if (take_start_info(arg) == 0)
            started = 1;
    } else if (cw_str_eq(cmd, "stop")) {
        stopped = 1;
    } else if (cw_str_eq(cmd, "horizon")) {
        if (horizon < 0 || step > horizon)
            horizon = step;
    } else if (cw_str_eq(cmd, "rejoin") && doc.n[arg].type == CW_MAP) {
        uint32_t na = cw_map_get(&doc, arg, "agent"), ns = cw_map_get(&doc, arg, "step");
        if (!na || !ns || doc.n[na].type != CW_INT || doc.n[ns].type != CW_INT) {
            bad(CW_R_DECODE);
            return;
        }
        int64_t n = doc.n[na].v.i, J = doc.n[ns].v.i;
        if (n == opt.id) {
            if (!started && take_start_info(arg) == 0)
                started = 1;
            if (J > done + 1)
                rejoin_to = J;
        } else {
            on_rejoin((int32_t)n, J);
        }
    }
}

/* '@cornet_lv/<fleet>/<role>/<id>' and '@cornet_lv/<fleet>/edge/<src>/<dst>/<slot>' (shared/keys.py) */
static void on_liveliness(const char *key, int put_)
{
    char buf[SLOT_BYTES + 1], *parts[8];
    int n = 0;
    strncpy(buf, key, SLOT_BYTES);
    buf[SLOT_BYTES] = 0;
    for (char *p = buf, *s = buf;; p++) {
        if (*p == '/' || *p == 0) {
            int end = *p == 0;
            *p = 0;
            if (n < 8)
                parts[n] = s;
            n++;
            s = p + 1;
            if (end)
                break;
        }
    }
    char *endp;
    if (n == 6 && strcmp(parts[2], "edge") == 0) {
        long src = strtol(parts[3], &endp, 10);
        if (*endp) return;
        long dst = strtol(parts[4], &endp, 10);
        if (*endp) return;
        long long slot = strtoll(parts[5], &endp, 10);
        if (*endp || src != opt.id) return;
        int i;
        for (i = 0; i < n_out_edges; i++)
            if (out_edges[i].dst == dst && out_edges[i].slot == slot)
                break;
        if (i == n_out_edges) {        /* bounded: CORNET_EDGE_SLOTS keys per receiver */
            if (!put_ || n_out_edges == MAX_EDGES)
                return;
            out_edges[i].dst = dst;
            out_edges[i].slot = slot;
            out_edges[i].puts = 0;
            n_out_edges++;
        }
        out_edges[i].present = put_;
        out_edges[i].puts += put_ ? 1 : 0;
        return;
    }
    if (n != 4 || (strcmp(parts[2], "leader") && strcmp(parts[2], "agent") && strcmp(parts[2], "coordinator")))
        return;
    long id = strtol(parts[3], &endp, 10);
    if (*endp || !*parts[3])
        return;
    if (strcmp(parts[2], "coordinator") == 0)
        coordinator_alive = put_;
    else
        set_dead((int32_t)id, !put_);
}

static item_t cur_item;

static void handle(const item_t *it)
{
    switch (it->tag) {
    case T_OUT: receive(it->src, it->data, it->len); break;
    case T_ASSIGN: on_assign(it->data, it->len); break;
    case T_CLOCK: on_clock(it->data, it->len); break;
    case T_LV: {
        char key[SLOT_BYTES + 1];
        memcpy(key, it->data, it->len);
        key[it->len] = 0;
        on_liveliness(key, it->put);
    } break;
    }
}

/* Handle one inbox item, waiting at most `timeout` s; then everything queued (Node.pump). */
static int pump(double timeout)
{
    pthread_mutex_lock(&ib_mu);
    if (f_used == 0 && timeout > 0) {
        struct timespec t;
        clock_gettime(CLOCK_MONOTONIC, &t);
        double end = (double)t.tv_sec + 1e-9 * (double)t.tv_nsec + timeout;
        t.tv_sec = (time_t)end;
        t.tv_nsec = (long)((end - (double)t.tv_sec) * 1e9);
        while (f_used == 0 && pthread_cond_timedwait(&ib_cv, &ib_mu, &t) != ETIMEDOUT) {
        }
    }
    int got = 0;
    while (dequeue(&cur_item)) {       /* copied out: the callbacks go on filling the FIFO */
        pthread_mutex_unlock(&ib_mu);
        handle(&cur_item);
        got = 1;
        pthread_mutex_lock(&ib_mu);
    }
    pthread_mutex_unlock(&ib_mu);
    return got;
}

/* ------------------------------------------------------------------ progress, report */
static uint8_t txbuf[8192];
static double last_progress;

static void counters_body(cw_writer *w)
{
    long long inv = ib_oversize, nr = 0;
    for (int i = 0; i < CW_NREASONS; i++) {
        inv += c.invalid[i];
        nr += c.invalid[i] != 0;
    }
    nr += ib_oversize && !c.invalid[CW_R_DECODE];
    cw_map(w, 16);
    cw_str(w, "received"); cw_int64(w, c.received);
    cw_str(w, "invalid"); cw_int64(w, inv);
    cw_str(w, "invalid_by_reason");
    cw_map(w, (uint32_t)nr);
    for (int i = 0; i < CW_NREASONS; i++)
        if (c.invalid[i] || (i == CW_R_DECODE && ib_oversize)) {
            cw_str(w, CW_REASONS[i]);
            cw_int64(w, c.invalid[i] + (i == CW_R_DECODE ? ib_oversize : 0));
        }
    cw_str(w, "stale"); cw_int64(w, c.stale);
    cw_str(w, "late"); cw_int64(w, c.late);
    cw_str(w, "overruns"); cw_int64(w, c.overruns);
    cw_str(w, "timeouts"); cw_int64(w, c.timeouts);
    cw_str(w, "absent_dead"); cw_int64(w, c.absent_dead);
    cw_str(w, "rejoins"); cw_int64(w, c.rejoins);
    cw_str(w, "held"); cw_int64(w, c.held);
    cw_str(w, "plant_lost"); cw_int64(w, c.plant_lost);
    cw_str(w, "revived"); cw_int64(w, c.revived);
    cw_str(w, "resubscribed"); cw_int64(w, c.resubscribed);
    cw_str(w, "inbox_full"); cw_int64(w, ib_full);
    int np = 0;
    for (int i = 0; i < n_out_edges; i++)
        np += out_edges[i].present;
    cw_str(w, "edges");              /* [[dst, slot, puts], ...] of the tokens present */
    cw_array(w, (uint32_t)np);
    for (int i = 0; i < n_out_edges; i++)
        if (out_edges[i].present) {
            cw_array(w, 3);
            cw_int64(w, out_edges[i].dst);
            cw_int64(w, out_edges[i].slot);
            cw_int64(w, out_edges[i].puts);
        }
    cw_str(w, "edge_epoch"); cw_int64(w, edge_epoch);
}

static void send_counters(const z_loaned_publisher_t *p, int kind)
{
    cw_writer w;
    cw_init(&w, txbuf, sizeof txbuf);
    cw_array(&w, 5);
    cw_int64(&w, CW_WIRE_VERSION);
    cw_int64(&w, kind);
    cw_int64(&w, opt.id);
    cw_int64(&w, done);
    counters_body(&w);
    if (!w.overflow)
        put(p, w.buf, w.len);
}

static void progress(int force)
{
    double now = mono();
    if (force || now - last_progress > PROGRESS_EVERY) {
        last_progress = now;
        send_counters(z_loan(pub_progress), CW_PROGRESS);
    }
}

/* ------------------------------------------------------------------ the agent */
static cornet_step_t st;
static cornet_plant_t pl;
static double ys[CORNET_DIM(CORNET_P1)], yd[CORNET_DIM(CORNET_P2)];
static int64_t exact_step;
static int64_t slot_steps[CORNET_DELAY + 1];
static int64_t prev_rt = -1;

#define ROW (CORNET_N + CORNET_Q + CORNET_M + CORNET_NZ + CORNET_P1 + 2 * CORNET_P2 + 1)
static double tel_rows[TEL_BATCH][ROW];
static int64_t tel_steps[TEL_BATCH];
static int tel_n;

static void tel_flush(void)
{
    if (!tel_n)
        return;
    cw_writer w;
    cw_init(&w, txbuf, sizeof txbuf);
    cw_array(&w, 6);
    cw_int64(&w, CW_WIRE_VERSION);
    cw_int64(&w, CW_TELEM_AGENT);
    cw_int64(&w, opt.id);
    cw_int64(&w, tel_steps[tel_n - 1]);
    cw_bin_i64(&w, tel_steps, (uint32_t)tel_n);
    cw_bin_f64(&w, &tel_rows[0][0], (uint32_t)(tel_n * ROW));
    if (!w.overflow)
        put(z_loan(pub_tel), w.buf, w.len);
    tel_n = 0;
}

static void copy(double **p, const double *v, int n)
{
    memcpy(*p, v, sizeof(double) * (size_t)n);
    *p += n;
}

/* a row [x, w, u, z, y_s, y_d, yhat, exact] (shared/wire.py agent_row_widths) */
static void telemetry(int64_t k)
{
    double *p = tel_rows[tel_n];
    copy(&p, pl.x, CORNET_N);
    copy(&p, pl.w, CORNET_Q);
    copy(&p, st.u, CORNET_M);
    copy(&p, st.z, CORNET_NZ);
    copy(&p, ys, CORNET_P1);
    copy(&p, yd, CORNET_P2);
    copy(&p, st.yhat, CORNET_P2);
    *p = exact_step == k ? 1.0 : 0.0;
    tel_steps[tel_n++] = k;
    if (tel_n == TEL_BATCH)
        tel_flush();
}

static void send_out(int64_t k)
{
    uint8_t buf[64 + 16 * CORNET_DIM(CORNET_P2)];
    cw_writer w;
    cw_init(&w, buf, sizeof buf);
    cw_array(&w, 6);
    cw_int64(&w, CW_WIRE_VERSION);
    cw_int64(&w, CW_OUT);
    cw_int64(&w, opt.id);
    cw_int64(&w, k);
    cw_bin_f64(&w, yd, CORNET_P2);
    cw_bin_f64(&w, st.yhat, CORNET_P2);
    put(z_loan(pub_out), w.buf, w.len);
}

static void check_finite(int64_t k)
{
    double s = 0.0;
    for (int i = 0; i < CORNET_NZ; i++)
        s += st.z[i];
    for (int i = 0; i < CORNET_N; i++)
        s += pl.x[i];
    if (!isfinite(s)) {
        fprintf(stderr, "cornet_c_agent %d: error: own state became non-finite at step %lld (observer z or plant x; "
                "the design diverges at this dt/eps); stopping\n", opt.id, (long long)k);
        tel_flush();
        die(EXIT_NONFINITE);
    }
}

static void advance(int count, int64_t k, int exact)
{
    if (cornet_advance(&st, count, weights, r_nb) != 0) {
        fprintf(stderr, "cornet_c_agent %d: error: step %lld: no observer matrices for the in-degree\n", opt.id,
                (long long)k);
        die(2);
    }
    if (exact)
        exact_step = k + 1;
}

/* lockstep --------------------------------------------------------- */
static int collect_lockstep(int64_t m)
{
    lo = m;
    double t_end = -1;
    while (missing(m) && rejoin_to < 0) {
        double now = mono();
        if (t_end < 0)
            t_end = now + info.timeout;
        else if (now > t_end) {
            c.timeouts++;
            break;
        }
        double wait = t_end - now;
        pump(wait < 0.05 ? wait : 0.05);
    }
    return take_lockstep(m);
}

static void execute_lockstep(int64_t k)
{
    cornet_plant_measure(&pl, ys, yd);
    cornet_observe(&st, k, ys, yd);
    check_finite(k);
    send_out(k);
    telemetry(k);
    cornet_plant_actuate(&pl, st.u);
    int64_t m = k - CORNET_DELAY;
    int count = 0, exact = 1;
    if (m >= 0) {
        if (n_pending && pending[0].s <= m)
            apply_assignments(m);
        if (cur.n && m >= joined)
            count = collect_lockstep(m);
        exact = count == cur.n;
        lo = m + 1;
    }
    advance(count, k, exact);
    done = k;
}

static void jump(int64_t k, int64_t J)
{
    for (int64_t kk = k; kk < J; kk++) {
        cornet_plant_actuate(&pl, st.u);
        cornet_predict(&st);
    }
    joined = J;
    if (J - CORNET_DELAY > lo)
        lo = J - CORNET_DELAY;
    done = J - 1;
    c.rejoins++;
    progress(1);
}

static int wait_grant(int64_t k, double timeout)
{
    double t_last = mono();
    progress(1);
    while (grant < k) {
        if (stopped)
            return 0;
        if (rejoin_to >= 0)
            return 1;
        int64_t g = grant;
        pump(0.02);
        progress(0);
        double now = mono();
        if (grant != g)
            t_last = now;
        else if (now - t_last > (coordinator_alive ? timeout : (timeout > opt.wait ? timeout : opt.wait)))
            return 0;
    }
    return 1;
}

static void run_lockstep(int64_t K, int64_t k0)
{
    joined = k0;
    if (k0 - CORNET_DELAY > lo)
        lo = k0 - CORNET_DELAY;
    int64_t k = k0;
    while (k < K) {
        if (grant < k && !wait_grant(k, GRANT_TIMEOUTS * info.timeout))
            return;
        if (rejoin_to >= 0) {
            int64_t J = rejoin_to;
            rejoin_to = -1;
            if (J > k) {
                jump(k, J);
                k = J;
                continue;
            }
        }
        execute_lockstep(k);
        if ((k & 7) == 7) {
            pump(0);
            progress(1);
        }
        k++;
    }
}

/* realtime --------------------------------------------------------- */
static void advance_rt(int64_t kp)
{
    int64_t m = kp - CORNET_DELAY;
    int count = 0, exact = 1;
    if (m >= 0) {
        if (n_pending && pending[0].s <= m)
            apply_assignments(m);
        if (horizon >= 0 && m > horizon)
            c.held++;
        own_slot_step = slot_steps[m % (CORNET_DELAY + 1)];
        long long late0 = c.late;
        if (cur.n && m >= joined)
            count = take_realtime(m, info.stale);
        exact = count == cur.n && c.late == late0 && own_slot_step == m;
        lo = m + 1 - info.stale;
    }
    advance(count, kp, exact);
}

static void execute_realtime(int64_t k)
{
    if (prev_rt >= 0) {
        advance_rt(prev_rt);
        prev_rt = -1;
    }
    cornet_plant_measure(&pl, ys, yd);
    cornet_observe(&st, k, ys, yd);
    check_finite(k);
    slot_steps[k % (CORNET_DELAY + 1)] = k;
    own_steps[k % H] = k;
    memcpy(own_vals[k % H], CORNET_OWN_RESIDUAL ? st.r : yd, sizeof(double) * CORNET_P2);
    send_out(k);
    telemetry(k);
    cornet_plant_actuate(&pl, st.u);
    prev_rt = k;
    done = k;
}

static void skip_realtime(int64_t k, int64_t late)
{
    if (prev_rt >= 0) {
        advance_rt(prev_rt);
        prev_rt = -1;
    }
    for (int64_t kk = k; kk < k + late; kk++) {
        cornet_plant_measure(&pl, ys, yd);
        telemetry(kk);
        cornet_plant_actuate(&pl, st.u);
        cornet_predict(&st);
    }
    done = k + late - 1;
}

static void sleep_until(double t)
{
    double now = mono();
    while (now < t) {
        pump(t - now);
        now = mono();
    }
}

static void run_realtime(int64_t K, int64_t k0)
{
    double t0 = mono() + (info.t0 - wall()), dt = info.dt;
    prev_rt = -1;
    for (int i = 0; i <= CORNET_DELAY; i++)
        slot_steps[i] = -1;
    own_slot_step = -1;
    joined = k0;
    int64_t k = k0;
    while (k < K) {
        double deadline = t0 + (double)k * dt;
        sleep_until(deadline);
        double now = mono();
        if (stopped)
            break;
        rejoin_to = -1;
        if (now > deadline + dt) {
            int64_t late = (int64_t)((now - deadline) / dt);
            if (late > K - k)
                late = K - k;
            skip_realtime(k, late);
            c.overruns += late;
            k += late;
            continue;
        }
        execute_realtime(k);
        if ((k & 15) == 15)
            progress(1);
        k++;
    }
    if (prev_rt >= 0)
        advance_rt(prev_rt);
}

/* ------------------------------------------------------------------ start-up */
static void usage(const char *why)
{
    fprintf(stderr, "cornet_c_agent: error: %s\nusage: cornet_c_agent --id I [--fleet F] [--run-mode lockstep|realtime] "
            "[-m client|peer] [-e ENDPOINT]... [-l ENDPOINT]... [--no-multicast-scouting] [--wait S] [--rejoin] "
            "[--priority P]\n", why);
    die(2);
}

static void parse_args(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--rejoin")) { opt.rejoin = 1; continue; }
        if (!strcmp(a, "--no-multicast-scouting")) { opt.no_multicast = 1; continue; }
        if (v == NULL) {
            char m[160];
            snprintf(m, sizeof m, "option %s needs a value (or is unknown)", a);
            usage(m);
        }
        i++;
        char *end;
        if (!strcmp(a, "--id")) {
            long id = strtol(v, &end, 10);
            if (*end || id != CORNET_AGENT_ID) {
                char m[200];
                snprintf(m, sizeof m, "--id %s: this program is agent %d's (generated from its bundle)", v,
                         CORNET_AGENT_ID);
                usage(m);
            }
            opt.id = (int)id;
        } else if (!strcmp(a, "--fleet")) {
            for (const char *p = v; *p; p++)
                if (!((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') || *p == '_' || *p == '-'))
                    usage("--fleet: use only letters, digits, '_' and '-'");
            if (!*v) usage("--fleet: empty");
            opt.fleet = v;
        } else if (!strcmp(a, "--run-mode")) {
            if (strcmp(v, "lockstep") && strcmp(v, "realtime")) usage("--run-mode is lockstep or realtime");
            opt.run_mode = v;
        } else if (!strcmp(a, "-m") || !strcmp(a, "--mode")) {
            if (strcmp(v, "client") && strcmp(v, "peer")) usage("-m is client or peer (zenoh-pico has no router mode)");
            opt.mode = v;
        } else if (!strcmp(a, "-e") || !strcmp(a, "--connect")) {
            if (opt.nconnect == 8) usage("at most 8 -e endpoints");
            opt.connect[opt.nconnect++] = v;
        } else if (!strcmp(a, "-l") || !strcmp(a, "--listen")) {
            if (opt.nlisten == 8) usage("at most 8 -l endpoints");
            opt.listen[opt.nlisten++] = v;
        } else if (!strcmp(a, "--priority")) {
            long pr = strtol(v, &end, 10);
            if (*end || pr < 1 || pr > 99) usage("--priority is a SCHED_FIFO priority, 1..99");
            opt.priority = (int)pr;
        } else if (!strcmp(a, "--wait")) {
            opt.wait = strtod(v, &end);
            if (*end || !(opt.wait > 0)) usage("--wait must be a positive number of seconds");
        } else {
            char m[160];
            snprintf(m, sizeof m, "unknown option %s", a);
            usage(m);
        }
    }
    if (opt.id == 0)
        usage("--id is required");
}

static volatile int bundle_state;     /* 0 waiting, 1 matched, -1 differs */
static char bundle_got[65];
static pthread_mutex_t bmu = PTHREAD_MUTEX_INITIALIZER;

static void on_bundle_reply(z_loaned_reply_t *reply, void *ctx)
{
    (void)ctx;
    if (!z_reply_is_ok(reply))
        return;
    const z_loaned_bytes_t *p = z_sample_payload(z_reply_ok(reply));
    z_owned_slice_t s;
    if (z_bytes_to_slice(p, &s) < 0)
        return;
    char hex[65];
    cornet_sha256_hex(z_slice_data(z_loan(s)), z_slice_len(z_loan(s)), hex);
    z_drop(z_move(s));
    pthread_mutex_lock(&bmu);
    memcpy(bundle_got, hex, sizeof hex);
    bundle_state = strcmp(hex, CORNET_BUNDLE_SHA256) == 0 ? 1 : -1;
    pthread_mutex_unlock(&bmu);
}

/* The coordinator's bundle of this agent must be the one this program was generated from. */
static void check_bundle(void)
{
    char key[256];
    snprintf(key, sizeof key, "%s/bundle/agent/%d", key_root, opt.id);
    double deadline = mono() + opt.wait;
    while (1) {
        z_view_keyexpr_t ke;
        z_view_keyexpr_from_str(&ke, key);
        z_owned_closure_reply_t cb;
        z_closure(&cb, on_bundle_reply, NULL, NULL);
        z_get_options_t o;
        z_get_options_default(&o);
        o.timeout_ms = 1000;
        z_get(z_loan(session), z_loan(ke), "", z_move(cb), &o);
        double until = mono() + 1.0;
        while (mono() < until && bundle_state == 0) {
            pump(0.05);
            progress(0);
        }
        pthread_mutex_lock(&bmu);
        int s = bundle_state;
        pthread_mutex_unlock(&bmu);
        if (s == 1)
            return;
        if (s == -1) {
            fprintf(stderr, "cornet_c_agent %d: error: the fleet's bundle at %s has SHA-256 %s, this program was "
                    "generated from %s: regenerate it (cornet codegen) for this fleet\n", opt.id, key, bundle_got,
                    CORNET_BUNDLE_SHA256);
            die(2);
        }
        if (mono() > deadline) {
            fprintf(stderr, "cornet_c_agent %d: error: no bundle at %s within %g s: is the coordinator of fleet "
                    "'%s' running and reachable?\n", opt.id, key, opt.wait, opt.fleet);
            die(2);
        }
    }
}

static void wait_for(int *flag, int64_t *val, const char *what)
{
    double deadline = mono() + opt.wait;
    while (flag ? !*flag : *val < 0) {
        if (mono() > deadline) {
            fprintf(stderr, "cornet_c_agent: agent %d: no %s from the coordinator within %g s\n", opt.id, what, opt.wait);
            die(3);
        }
        pump(0.02);
        progress(0);
    }
}

static void finish(void)
{
    char key[256];
    snprintf(key, sizeof key, "%s/agent/%d/report", key_root, opt.id);
    z_owned_publisher_t pub_report;
    if (declare_pub(&pub_report, key, 1) < 0)
        return;
    progress(1);
    double now = mono(), deadline = now + info.linger, last = 0;
    while (!stopped && now < deadline) {
        if (now - last > 0.2) {
            send_counters(z_loan(pub_report), CW_REPORT);
            last = now;
        }
        pump(0.05);
        now = mono();
    }
    z_drop(z_move(pub_report));
}

/* samples zenoh-pico dropped on a key expression id it no longer knew (a patch of the cached
 * build, coordinator/embedded/c_build.py; weak: absent from an unpatched zenoh-pico) */
extern size_t _z_cornet_unknown_keyexpr_drops __attribute__((weak));

int main(int argc, char **argv)
{
    parse_args(argc, argv);
    lockstep = strcmp(opt.run_mode, "lockstep") == 0;
    {   /* this session's id for the edge reports: 31 bits, not repeated by a restart */
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        edge_epoch = (int64_t)(((uint64_t)ts.tv_nsec * 2654435761u) ^ ((uint64_t)ts.tv_sec << 7)
                               ^ ((uint64_t)getpid() << 11)) & 0x7FFFFFFF;
    }
    if (!lockstep) {
#ifdef __linux__
        prctl(PR_SET_TIMERSLACK, 1UL);     /* wake at the deadline, not up to 50 us after it */
#endif
        if (opt.priority) {                /* before z_open: zenoh-pico's thread inherits it */
            struct sched_param sp = {.sched_priority = opt.priority};
            if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
                fprintf(stderr, "cornet_c_agent %d: warning: --priority %d: SCHED_FIFO refused (%s): running at the "
                        "ordinary priority\n", CORNET_AGENT_ID, opt.priority, strerror(errno));
        }
    }
    snprintf(key_root, sizeof key_root, "cornet/%s", opt.fleet);
    snprintf(lv_root, sizeof lv_root, "@cornet_lv/%s", opt.fleet);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&ib_cv, &ca);

    z_owned_config_t config;
    z_config_default(&config);
    zp_config_insert(z_loan_mut(config), Z_CONFIG_MODE_KEY, opt.mode);
    for (int i = 0; i < opt.nconnect; i++)
        zp_config_insert(z_loan_mut(config), Z_CONFIG_CONNECT_KEY, opt.connect[i]);
    for (int i = 0; i < opt.nlisten; i++)
        zp_config_insert(z_loan_mut(config), Z_CONFIG_LISTEN_KEY, opt.listen[i]);
    if (opt.no_multicast)
        zp_config_insert(z_loan_mut(config), Z_CONFIG_MULTICAST_SCOUTING_KEY, "false");
    double t_open = mono();
    while (z_open(&session, z_move(config), NULL) < 0) {     /* a router started at the same time */
        if (mono() - t_open > opt.wait) {
            fprintf(stderr, "cornet_c_agent %d: error: cannot open the zenoh session (%s%s) within %g s\n", opt.id,
                    opt.mode, opt.nconnect ? ", connecting to the -e endpoints" : "", opt.wait);
            return 2;
        }
        struct timespec t = {0, 100000000};
        nanosleep(&t, NULL);
        z_config_default(&config);
        zp_config_insert(z_loan_mut(config), Z_CONFIG_MODE_KEY, opt.mode);
        for (int i = 0; i < opt.nconnect; i++)
            zp_config_insert(z_loan_mut(config), Z_CONFIG_CONNECT_KEY, opt.connect[i]);
        for (int i = 0; i < opt.nlisten; i++)
            zp_config_insert(z_loan_mut(config), Z_CONFIG_LISTEN_KEY, opt.listen[i]);
        if (opt.no_multicast)
            zp_config_insert(z_loan_mut(config), Z_CONFIG_MULTICAST_SCOUTING_KEY, "false");
    }
    session_open = 1;
    char key[256];
    /* subscribers first, the liveliness token last (agent/node.py) */
    snprintf(key, sizeof key, "%s/clock", key_root);
    if (declare_sub(&sub_clock, key, on_sample_clock, NULL) < 0) usage("cannot subscribe to the clock");
    {
        snprintf(key, sizeof key, "%s/**", lv_root);
        z_view_keyexpr_t ke;
        z_view_keyexpr_from_str(&ke, key);
        z_owned_closure_sample_t cb;
        z_closure(&cb, on_sample_lv, NULL, NULL);
        z_liveliness_subscriber_options_t lo_;
        z_liveliness_subscriber_options_default(&lo_);
        lo_.history = true;
        if (z_liveliness_declare_subscriber(z_loan(session), &sub_lv, z_loan(ke), z_move(cb), &lo_) < 0)
            usage("cannot subscribe to liveliness");
    }
    snprintf(key, sizeof key, "%s/agent/%d/out", key_root, opt.id);
    if (declare_pub(&pub_out, key, lockstep) < 0) usage("cannot declare the output publisher");
    snprintf(key, sizeof key, "%s/telemetry/agent/%d", key_root, opt.id);
    if (declare_pub(&pub_tel, key, lockstep) < 0) usage("cannot declare the telemetry publisher");
    snprintf(key, sizeof key, "%s/agent/%d/progress", key_root, opt.id);
    if (declare_pub(&pub_progress, key, 1) < 0) usage("cannot declare the progress publisher");
    snprintf(key, sizeof key, "%s/agent/%d/assign", key_root, opt.id);
    if (declare_sub(&sub_assign, key, on_sample_assign, NULL) < 0) usage("cannot subscribe to the assignments");

    cornet_step_init(&st);
    cornet_plant_init(&pl);
    check_bundle();
    snprintf(key, sizeof key, "%s/agent/%d", lv_root, opt.id);
    {
        z_view_keyexpr_t ke;
        z_view_keyexpr_from_str(&ke, key);
        z_liveliness_declare_token(z_loan(session), &alive_token, z_loan(ke), NULL);
    }
    if (opt.rejoin)
        wait_for(NULL, &rejoin_to, "rejoin");
    else
        wait_for(&started, NULL, "start");
    if (info.ring > RING_MAX || info.ring < 1) {
        fprintf(stderr, "cornet_c_agent %d: error: the coordinator's ring of %lld slots is more than this program's "
                "%d (RING_MAX): a smaller --window, or rebuild with a larger RING_MAX\n", opt.id, (long long)info.ring,
                RING_MAX);
        die(2);
    }
    H = info.ring;
    for (int i = 0; i < CORNET_NMAX; i++)     /* rebuilt empty (NeighbourTable.set_window); unused rings untouched */
        if (rings[i].used) {
            ring_clear(&rings[i]);
            rings[i].since = rings[i].first_needed;
        }
    for (int i = 0; i < H; i++)
        own_steps[i] = -1;
    int64_t k0 = 0;
    if (opt.rejoin) {
        k0 = rejoin_to;
        rejoin_to = -1;
        if (!lockstep) {
            double t0 = mono() + (info.t0 - wall());
            int64_t kc = (int64_t)((mono() - t0) / info.dt) + 1;
            if (kc > k0)
                k0 = kc;
        }
        /* no checkpoint in this program: the plant from x_init carried to k0 with u = 0, the
         * observer afresh (agent/process.py restore without a checkpoint) */
        double u0[CORNET_DIM(CORNET_M)] = {0};
        for (int64_t k = 0; k < k0; k++)
            cornet_plant_actuate(&pl, u0);
        c.rejoins++;
        fprintf(stderr, "cornet_c_agent %d: rejoins at step %lld: no checkpoint: plant from x_init, observer afresh, "
                "carried to step %lld with u held\n", opt.id, (long long)k0, (long long)k0);
    }
    if (lockstep)
        run_lockstep(info.steps, k0);
    else
        run_realtime(info.steps, k0);
    tel_flush();
    finish();
    /* undeclare while the session is open (the peers drop our edges and subscriptions at
     * once), then close it, which stops its background task, then free it */
    for (int i = 0; i < CORNET_NMAX; i++)
        if (rings[i].used && rings[i].subscribed)
            unsubscribe(&rings[i]);
    for (int i = 0; i < n_tokens; i++)
        z_liveliness_undeclare_token(z_move(tokens[i].tok));
    z_drop(z_move(sub_assign));
    z_drop(z_move(sub_lv));
    z_drop(z_move(sub_clock));
    z_drop(z_move(pub_out));
    z_drop(z_move(pub_tel));
    z_drop(z_move(pub_progress));
    z_drop(z_move(alive_token));
    z_close(z_loan_mut(session), NULL);
    session_open = 0;
    z_drop(z_move(session));
    if (&_z_cornet_unknown_keyexpr_drops != NULL && _z_cornet_unknown_keyexpr_drops > 0)
        fprintf(stderr, "cornet_c_agent %d: zenoh-pico dropped %zu message(s) on a key expression id undeclared "
                "while they were in flight (unsubscribed neighbours)\n", opt.id, _z_cornet_unknown_keyexpr_drops);
    return 0;
}
