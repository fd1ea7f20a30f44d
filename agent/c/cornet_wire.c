/* The msgpack subset of cornet's wire format: see cornet_wire.h. */
#include "cornet_wire.h"
#include <math.h>
#include <string.h>

const char *const CW_REASONS[CW_NREASONS] = {"decode", "version", "kind", "sender", "step", "dims", "nonfinite",
                                             "old_step", "ahead", "duplicate", "unsigned", "signature", "replay"};

/* body fields per kind (shared/wire.py KINDS) */
static int kind_fields(int64_t kind)
{
    switch (kind) {
    case CW_OUT: case CW_TELEM_AGENT: case CW_TELEM_LEADER: case CW_ASSIGN: case CW_CLOCK: case CW_TELEM_MEASURED:
        return 2;
    case CW_PROGRESS: case CW_EDGES: case CW_REPORT: case CW_PLANT_CMD:
        return 1;
    case CW_SIGNED: case CW_PLANT_MEAS:
        return 3;
    default:
        return -1;
    }
}

typedef struct { const uint8_t *p; size_t len, pos; cw_doc *d; } parser;

static int need(parser *ps, size_t n) { return ps->len - ps->pos >= n ? 0 : -1; }

static uint64_t be(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v = (v << 8) | p[i];
    return v;
}

/* strict UTF-8 (Python's decoder): no overlongs, no surrogates, at most U+10FFFF */
static int utf8_ok(const uint8_t *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) { i++; continue; }
        int extra;
        uint32_t cp;
        if (c >= 0xc2 && c <= 0xdf) { extra = 1; cp = c & 0x1f; }
        else if (c >= 0xe0 && c <= 0xef) { extra = 2; cp = c & 0x0f; }
        else if (c >= 0xf0 && c <= 0xf4) { extra = 3; cp = c & 0x07; }
        else return 0;
        if (n - i < (size_t)extra + 1) return 0;
        for (int k = 1; k <= extra; k++) {
            if ((s[i + k] & 0xc0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + k] & 0x3f);
        }
        if ((extra == 2 && cp < 0x800) || (extra == 3 && cp < 0x10000) || cp > 0x10ffff
            || (cp >= 0xd800 && cp <= 0xdfff))
            return 0;
        i += (size_t)extra + 1;
    }
    return 1;
}

static int value(parser *ps, int depth, int as_key);

static int container(parser *ps, uint32_t idx, uint32_t n, int is_map, int depth)
{
    for (uint32_t i = 0; i < n; i++) {
        if (is_map && value(ps, depth + 1, 1) < 0)
            return -1;
        if (value(ps, depth + 1, 0) < 0)
            return -1;
    }
    (void)idx;
    return 0;
}

static int value(parser *ps, int depth, int as_key)
{
    if (depth > CW_MAX_DEPTH || ps->d->count >= CW_MAX_NODES || need(ps, 1))
        return -1;
    uint32_t idx = ps->d->count++;
    cw_node *x = &ps->d->n[idx];
    uint8_t c = ps->p[ps->pos++];
    uint64_t n = 0;
    int hdr = 0;
    memset(x, 0, sizeof *x);
    if (c <= 0x7f) { x->type = CW_INT; x->v.i = c; }
    else if (c >= 0xe0) { x->type = CW_INT; x->v.i = (int8_t)c; }
    else if (c >= 0x80 && c <= 0x8f) { x->type = CW_MAP; n = c & 0x0f; }
    else if (c >= 0x90 && c <= 0x9f) { x->type = CW_ARRAY; n = c & 0x0f; }
    else if (c >= 0xa0 && c <= 0xbf) { x->type = CW_STR; n = c & 0x1f; }
    else switch (c) {
    case 0xc0: x->type = CW_NIL; break;
    case 0xc2: case 0xc3: x->type = CW_BOOL; x->v.b = c == 0xc3; break;
    case 0xc4: case 0xc5: case 0xc6: hdr = 1 << (c - 0xc4); x->type = CW_BIN; break;
    case 0xc7: case 0xc8: case 0xc9: hdr = 1 << (c - 0xc7); x->type = CW_EXT; break;
    case 0xca: if (need(ps, 4)) return -1; {
            uint32_t b = (uint32_t)be(ps->p + ps->pos, 4); float f; memcpy(&f, &b, 4);
            x->type = CW_FLOAT; x->v.f = f; ps->pos += 4; } break;
    case 0xcb: if (need(ps, 8)) return -1; {
            uint64_t b = be(ps->p + ps->pos, 8); double f; memcpy(&f, &b, 8);
            x->type = CW_FLOAT; x->v.f = f; ps->pos += 8; } break;
    case 0xcc: case 0xcd: case 0xce: case 0xcf: {
            int k = 1 << (c - 0xcc); if (need(ps, (size_t)k)) return -1;
            uint64_t u = be(ps->p + ps->pos, k); ps->pos += (size_t)k;
            if (u > (uint64_t)INT64_MAX) { x->type = CW_UINT; x->v.u = u; } else { x->type = CW_INT; x->v.i = (int64_t)u; }
        } break;
    case 0xd0: case 0xd1: case 0xd2: case 0xd3: {
            int k = 1 << (c - 0xd0); if (need(ps, (size_t)k)) return -1;
            uint64_t u = be(ps->p + ps->pos, k); ps->pos += (size_t)k;
            int64_t v = k == 1 ? (int8_t)u : k == 2 ? (int16_t)u : k == 4 ? (int32_t)u : (int64_t)u;
            x->type = CW_INT; x->v.i = v; } break;
    case 0xd4: case 0xd5: case 0xd6: case 0xd7: case 0xd8:
        if (need(ps, 1)) return -1;
        x->type = CW_EXT; n = 1u << (c - 0xd4); ps->pos++;   /* type byte, then the data */
        if (need(ps, n)) return -1;
        x->v.p = ps->p + ps->pos; x->len = (uint32_t)n; ps->pos += n; n = 0;
        break;
    case 0xd9: case 0xda: case 0xdb: hdr = 1 << (c - 0xd9); x->type = CW_STR; break;
    case 0xdc: case 0xdd: hdr = c == 0xdc ? 2 : 4; x->type = CW_ARRAY; break;
    case 0xde: case 0xdf: hdr = c == 0xde ? 2 : 4; x->type = CW_MAP; break;
    default: return -1;       /* 0xc1: never used */
    }
    if (hdr) {
        if (need(ps, (size_t)hdr)) return -1;
        n = be(ps->p + ps->pos, hdr);
        ps->pos += (size_t)hdr;
        if (x->type == CW_EXT) {       /* type byte, then n bytes */
            if (need(ps, 1)) return -1;
            ps->pos++;
            if (need(ps, n)) return -1;
            x->v.p = ps->p + ps->pos; x->len = (uint32_t)n; ps->pos += n; n = 0;
        }
    }
    if (x->type == CW_EXT) {
        /* Python decodes ext -1 (timestamp) itself and refuses other lengths than 4, 8, 12 */
        const uint8_t typ = ps->p[ps->pos - x->len - 1];
        if ((int8_t)typ == -1 && x->len != 4 && x->len != 8 && x->len != 12) return -1;
    }
    if (as_key && (x->type == CW_ARRAY || x->type == CW_MAP))
        return -1;             /* unhashable as a Python dict key */
    if (x->type == CW_STR || x->type == CW_BIN) {
        if (need(ps, n)) return -1;
        x->v.p = ps->p + ps->pos;
        x->len = (uint32_t)n;
        ps->pos += n;
        if (x->type == CW_STR && !utf8_ok(x->v.p, x->len)) return -1;
    } else if (x->type == CW_ARRAY || x->type == CW_MAP) {
        if (n > ps->len - ps->pos)          /* every item takes a byte at least */
            return -1;
        x->len = (uint32_t)n;
        if (container(ps, idx, (uint32_t)n, x->type == CW_MAP, depth) < 0)
            return -1;
    }
    x = &ps->d->n[idx];
    x->next = ps->d->count;
    return 0;
}

int cw_parse(cw_doc *d, const uint8_t *data, size_t len)
{
    parser ps = {data, len, 0, d};
    d->count = 0;
    if (value(&ps, 0, 0) < 0)
        return -1;
    return ps.pos == len ? 0 : -1;      /* trailing bytes: msgpack's ExtraData */
}

int cw_is_int(const cw_node *x) { return x->type == CW_INT || x->type == CW_UINT; }

int64_t cw_int(const cw_node *x, int *ok)
{
    *ok = x->type == CW_INT;
    return x->type == CW_INT ? x->v.i : 0;
}

int cw_str_eq(const cw_node *x, const char *s)
{
    size_t n = strlen(s);
    return x->type == CW_STR && x->len == n && memcmp(x->v.p, s, n) == 0;
}

uint32_t cw_map_get(const cw_doc *d, uint32_t map, const char *key)
{
    const cw_node *m = &d->n[map];
    if (m->type != CW_MAP)
        return 0;
    uint32_t i = cw_first(map);
    for (uint32_t k = 0; k < m->len; k++) {
        uint32_t v = d->n[i].next;
        if (cw_str_eq(&d->n[i], key))
            return v;
        i = d->n[v].next;
    }
    return 0;
}

int cw_header(const cw_doc *d, int *reason, uint32_t *idx, int *nfields)
{
    const cw_node *a = &d->n[0];
    if (d->count == 0 || a->type != CW_ARRAY || a->len < 4) {
        *reason = CW_R_DECODE;
        return -1;
    }
    uint32_t i = cw_first(0);
    int n = 0;
    for (uint32_t k = 0; k < a->len && k < 8; k++) {
        idx[n++] = i;
        i = d->n[i].next;
    }
    const cw_node *v = &d->n[idx[0]], *kind = &d->n[idx[1]], *snd = &d->n[idx[2]], *k = &d->n[idx[3]];
    if (v->type != CW_INT || v->v.i != CW_WIRE_VERSION) { *reason = CW_R_VERSION; return -1; }
    int f = kind->type == CW_INT ? kind_fields(kind->v.i) : -1;
    if (f < 0 || a->len != (uint32_t)(4 + f)) { *reason = CW_R_KIND; return -1; }
    if (!cw_is_int(snd)) { *reason = CW_R_SENDER; return -1; }
    if (!cw_is_int(k) || k->type == CW_UINT || k->v.i < -1 || k->v.i > ((int64_t)1 << 62)) {
        *reason = CW_R_STEP;
        return -1;
    }
    *nfields = n;
    return 0;
}

static int finite_bin(const cw_node *b, int p2, double *v)
{
    if (b->type != CW_BIN || b->len != 8u * (uint32_t)p2)
        return CW_R_DIMS;
    cw_read_f64(b->v.p, v, (uint32_t)p2);
    for (int i = 0; i < p2; i++)
        if (!isfinite(v[i]))
            return CW_R_NONFINITE;
    return -1;
}

int cw_decode_out(cw_doc *d, const uint8_t *data, size_t len, int64_t src, int p2, double *out, int64_t *k)
{
    uint32_t f[8];
    int nf, reason;
    if (cw_parse(d, data, len) < 0)
        return CW_R_DECODE;
    if (cw_header(d, &reason, f, &nf) < 0)
        return reason;
    if (d->n[f[1]].v.i != CW_OUT)
        return CW_R_KIND;
    const cw_node *snd = &d->n[f[2]];
    if (snd->type != CW_INT || snd->v.i != src)
        return CW_R_SENDER;
    if (d->n[f[3]].v.i < 0)
        return CW_R_STEP;
    if ((reason = finite_bin(&d->n[f[4]], p2, out)) >= 0)
        return reason;
    const cw_node *yh = &d->n[f[5]];
    if (src == 0) {
        if (yh->type != CW_BIN || yh->len != 0)
            return CW_R_DIMS;
    } else {
        double h[64];
        if (p2 > 64)
            return CW_R_DIMS;
        if ((reason = finite_bin(yh, p2, h)) >= 0)
            return reason;
        for (int i = 0; i < p2; i++)
            out[i] = out[i] - h[i];
    }
    *k = d->n[f[3]].v.i;
    return -1;
}

/* ---------------------------------------------------------------- writer */
void cw_init(cw_writer *w, uint8_t *buf, size_t cap) { w->buf = buf; w->cap = cap; w->len = 0; w->overflow = 0; }

static void raw(cw_writer *w, const void *p, size_t n)
{
    if (w->cap - w->len < n) { w->overflow = 1; return; }
    memcpy(w->buf + w->len, p, n);
    w->len += n;
}

static void byte_be(cw_writer *w, uint8_t tag, uint64_t v, int n)
{
    uint8_t b[9];
    b[0] = tag;
    for (int i = 0; i < n; i++)
        b[1 + i] = (uint8_t)(v >> (8 * (n - 1 - i)));
    raw(w, b, (size_t)n + 1);
}

void cw_array(cw_writer *w, uint32_t n)
{
    if (n < 16) { uint8_t b = (uint8_t)(0x90 | n); raw(w, &b, 1); }
    else if (n < 65536) byte_be(w, 0xdc, n, 2);
    else byte_be(w, 0xdd, n, 4);
}

void cw_map(cw_writer *w, uint32_t n)
{
    if (n < 16) { uint8_t b = (uint8_t)(0x80 | n); raw(w, &b, 1); }
    else if (n < 65536) byte_be(w, 0xde, n, 2);
    else byte_be(w, 0xdf, n, 4);
}

void cw_int64(cw_writer *w, int64_t v)
{
    if (v >= 0 && v < 128) { uint8_t b = (uint8_t)v; raw(w, &b, 1); }
    else if (v < 0 && v >= -32) { uint8_t b = (uint8_t)(int8_t)v; raw(w, &b, 1); }
    else byte_be(w, 0xd3, (uint64_t)v, 8);
}

void cw_float(cw_writer *w, double v)
{
    uint64_t b;
    memcpy(&b, &v, 8);
    byte_be(w, 0xcb, b, 8);
}

void cw_str(cw_writer *w, const char *s)
{
    size_t n = strlen(s);
    if (n < 32) { uint8_t b = (uint8_t)(0xa0 | n); raw(w, &b, 1); }
    else byte_be(w, 0xda, n, 2);
    raw(w, s, n);
}

void cw_bin(cw_writer *w, const void *p, uint32_t n)
{
    if (n < 256) byte_be(w, 0xc4, n, 1);
    else if (n < 65536) byte_be(w, 0xc5, n, 2);
    else byte_be(w, 0xc6, n, 4);
    raw(w, p, n);
}

void cw_nil(cw_writer *w) { uint8_t b = 0xc0; raw(w, &b, 1); }

void cw_bin_f64(cw_writer *w, const double *v, uint32_t n)
{
    uint32_t bytes = 8 * n;
    if (bytes < 256) byte_be(w, 0xc4, bytes, 1);
    else if (bytes < 65536) byte_be(w, 0xc5, bytes, 2);
    else byte_be(w, 0xc6, bytes, 4);
    for (uint32_t i = 0; i < n; i++) {
        uint64_t b;
        uint8_t o[8];
        memcpy(&b, &v[i], 8);
        for (int k = 0; k < 8; k++)
            o[k] = (uint8_t)(b >> (8 * k));
        raw(w, o, 8);
    }
}

void cw_bin_i64(cw_writer *w, const int64_t *v, uint32_t n)
{
    cw_bin_f64(w, (const double *)(const void *)v, n);    /* the same 8 bytes, little-endian */
}

void cw_read_f64(const uint8_t *p, double *out, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        uint64_t b = 0;
        for (int k = 7; k >= 0; k--)
            b = (b << 8) | p[8 * i + (uint32_t)k];
        memcpy(&out[i], &b, 8);
    }
}
