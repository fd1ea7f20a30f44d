/* The msgpack subset of cornet's wire format (shared/wire.py), without allocation.
 *
 * A message is one msgpack array [version, kind, sender, step, ...body]. Decoding parses the
 * whole payload into a fixed pool of nodes (a tree of at most CW_MAX_NODES values, nested at
 * most CW_MAX_DEPTH deep) and rejects what Python's msgpack.unpackb rejects (truncation,
 * trailing bytes, reserved byte 0xc1, invalid UTF-8 in a str, a container as a map key), so
 * that the C agent drops what the Python agent drops; the reasons are shared/wire.py REASONS. */
#ifndef CORNET_WIRE_H
#define CORNET_WIRE_H
#include <stddef.h>
#include <stdint.h>

#define CW_WIRE_VERSION 1
enum { CW_OUT = 1, CW_TELEM_AGENT = 2, CW_TELEM_LEADER = 3, CW_ASSIGN = 4, CW_CLOCK = 5, CW_PROGRESS = 6,
       CW_EDGES = 7, CW_REPORT = 8, CW_SIGNED = 9, CW_PLANT_MEAS = 16, CW_PLANT_CMD = 17, CW_TELEM_MEASURED = 18 };

/* shared/wire.py REASONS, in its order */
enum { CW_R_DECODE, CW_R_VERSION, CW_R_KIND, CW_R_SENDER, CW_R_STEP, CW_R_DIMS, CW_R_NONFINITE, CW_R_OLD_STEP,
       CW_R_AHEAD, CW_R_DUPLICATE, CW_R_UNSIGNED, CW_R_SIGNATURE, CW_R_REPLAY, CW_NREASONS };
extern const char *const CW_REASONS[CW_NREASONS];

typedef enum { CW_NIL, CW_BOOL, CW_INT, CW_UINT, CW_FLOAT, CW_STR, CW_BIN, CW_ARRAY, CW_MAP, CW_EXT } cw_type;

#define CW_MAX_NODES 512
#define CW_MAX_DEPTH 32

typedef struct {
    cw_type type;
    uint32_t len;           /* str/bin/ext: bytes; array: items; map: pairs */
    uint32_t next;          /* index of the next sibling (after this value's whole subtree) */
    union { int64_t i; uint64_t u; double f; int b; const uint8_t *p; } v;
} cw_node;

typedef struct {
    cw_node n[CW_MAX_NODES];
    uint32_t count;
} cw_doc;

/* Parse `data`; 0 or -1 (not msgpack as Python reads it, or over the pool's bounds). */
int cw_parse(cw_doc *d, const uint8_t *data, size_t len);
/* The node after index i's subtree; the first child of a container is i + 1. */
static inline uint32_t cw_first(uint32_t i) { return i + 1; }
/* Python's `type(x) is int` */
int cw_is_int(const cw_node *x);
/* the value of an int node within int64 (a uint above INT64_MAX: 0 and *ok = 0) */
int64_t cw_int(const cw_node *x, int *ok);
int cw_str_eq(const cw_node *x, const char *s);
/* map lookup by str key: the value's index, or 0 if absent (0 is never a value's index) */
uint32_t cw_map_get(const cw_doc *d, uint32_t map, const char *key);

/* Header check of shared/wire.py _header: returns -1 and sets *reason, or 0 with the indices
 * of the fields in idx[0..nfields-1] (nfields <= 8). */
int cw_header(const cw_doc *d, int *reason, uint32_t *idx, int *nfields);

/* An OUT sample of node `src` (shared/wire.py decode_out): -1 and the step in *k, with
 * r = y_d - yhat (leader: y_d0) in out[p2]; else the reason it is dropped (CW_R_*). */
int cw_decode_out(cw_doc *d, const uint8_t *data, size_t len, int64_t src, int p2, double *out, int64_t *k);

/* ---------------------------------------------------------------- writer */
typedef struct { uint8_t *buf; size_t cap, len; int overflow; } cw_writer;
void cw_init(cw_writer *w, uint8_t *buf, size_t cap);
void cw_array(cw_writer *w, uint32_t n);
void cw_map(cw_writer *w, uint32_t n);
void cw_int64(cw_writer *w, int64_t v);
void cw_float(cw_writer *w, double v);
void cw_str(cw_writer *w, const char *s);
void cw_bin(cw_writer *w, const void *p, uint32_t n);
void cw_nil(cw_writer *w);
/* little-endian float64 / int64 into a bin body (the wire's vectors) */
void cw_bin_f64(cw_writer *w, const double *v, uint32_t n);
void cw_bin_i64(cw_writer *w, const int64_t *v, uint32_t n);
/* read n little-endian float64 from p */
void cw_read_f64(const uint8_t *p, double *out, uint32_t n);
#endif
