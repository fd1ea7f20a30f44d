/* A zenoh-pico client that counts what it receives (bench/zenoh_pico_router_rate.py and
 * tests/test_zenoh_pico_qos.py): subscribes to bench/**, publishes cbench/c at 1 kHz (DROP),
 * prints the count received at each second of its run, then the total.
 *   zenoh_pico_sub ENDPOINT RUN_MS SIZE [STALL_MS]
 * STALL_MS: the first sample holds the read task that long (a client descheduled on a loaded
 * machine): the router's queue to this client congests for sure. */
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>
#include <zenoh-pico.h>
static volatile long n;
static int stall_ms;
static void cb(z_loaned_sample_t *s, void *a) {
    (void)s;
    (void)a;
    if (n++ == 0 && stall_ms) usleep(1000 * stall_ms);
}
int main(int argc, char **argv) {
    if (argc < 4) { fprintf(stderr, "usage: zenoh_pico_sub ENDPOINT RUN_MS SIZE [STALL_MS]\n"); return 2; }
    z_owned_config_t c;
    z_config_default(&c);
    zp_config_insert(z_loan_mut(c), Z_CONFIG_MODE_KEY, "client");
    zp_config_insert(z_loan_mut(c), Z_CONFIG_CONNECT_KEY, argv[1]);
    z_owned_session_t s;
    if (z_open(&s, z_move(c), NULL) < 0) { fprintf(stderr, "zenoh-pico: open failed\n"); return 1; }
    z_owned_closure_sample_t cl;
    z_closure(&cl, cb, NULL, NULL);
    z_view_keyexpr_t ke;
    z_view_keyexpr_from_str(&ke, "bench/**");
    z_owned_subscriber_t sub;
    if (z_declare_subscriber(z_loan(s), &sub, z_loan(ke), z_move(cl), NULL) < 0) return 1;
    z_owned_publisher_t pub;
    z_view_keyexpr_t pk;
    z_view_keyexpr_from_str(&pk, "cbench/c");
    z_publisher_options_t po;
    z_publisher_options_default(&po);
    po.congestion_control = Z_CONGESTION_CONTROL_DROP;
    z_declare_publisher(z_loan(s), &pub, z_loan(pk), &po);
    int ms = atoi(argv[2]), size = atoi(argv[3]);
    stall_ms = argc > 4 ? atoi(argv[4]) : 0;
    static char buf[1024];
    if (size > (int)sizeof buf) size = (int)sizeof buf;
    for (int i = 0; i < ms; i++) {
        usleep(1000);
        z_owned_bytes_t b;
        z_bytes_copy_from_buf(&b, (uint8_t *)buf, (size_t)size);
        z_publisher_put(z_loan(pub), z_move(b), NULL);
        if (i % 1000 == 999) { printf("%ld ", n); fflush(stdout); }   /* received by each second */
    }
    printf("\n%ld\n", n);
    z_drop(z_move(pub));
    z_drop(z_move(sub));
    z_drop(z_move(s));
    return 0;
}
