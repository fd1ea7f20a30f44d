/* Numeric-address getaddrinfo for the statically linked C agent (CMakeLists.txt CORNET_STATIC).
 *
 * glibc's getaddrinfo drags its name-service machinery (NSS, dlopen, the DNS resolver, iconv)
 * into a static program: ~120 kB of a ~1 MB binary, and a glibc-version dependency at run
 * time besides. zenoh-pico calls getaddrinfo only to turn an endpoint's host and port into a
 * socket address (src/system/unix/network.c), so the static program links these instead
 * (-Wl,--wrap=getaddrinfo,--wrap=freeaddrinfo): an IPv4 or IPv6 literal, or "localhost". A
 * name is refused with one message; `cornet run` resolves the names of its endpoints before it
 * starts a C agent (coordinator/embedded/c_fleet.py). */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

typedef struct {
    struct addrinfo ai;
    struct sockaddr_storage sa;
} cornet_ai;

int __wrap_getaddrinfo(const char *node, const char *service, const struct addrinfo *hints, struct addrinfo **res);
void __wrap_freeaddrinfo(struct addrinfo *ai);

int __wrap_getaddrinfo(const char *node, const char *service, const struct addrinfo *hints, struct addrinfo **res)
{
    int family = hints ? hints->ai_family : AF_UNSPEC;
    char *end = NULL;
    long port = service ? strtol(service, &end, 10) : 0;
    if (service && (*service == 0 || *end != 0 || port < 0 || port > 65535))
        return EAI_SERVICE;
    if (node == NULL || strcmp(node, "localhost") == 0)
        node = family == AF_INET6 ? "::1" : "127.0.0.1";
    cornet_ai *p = calloc(1, sizeof *p);
    if (p == NULL)
        return EAI_MEMORY;
    struct sockaddr_in *v4 = (struct sockaddr_in *)&p->sa;
    struct sockaddr_in6 *v6 = (struct sockaddr_in6 *)&p->sa;
    if (family != AF_INET6 && inet_pton(AF_INET, node, &v4->sin_addr) == 1) {
        v4->sin_family = AF_INET;
        v4->sin_port = htons((uint16_t)port);
        p->ai.ai_family = AF_INET;
        p->ai.ai_addrlen = sizeof *v4;
    } else if (family != AF_INET && inet_pton(AF_INET6, node, &v6->sin6_addr) == 1) {
        v6->sin6_family = AF_INET6;
        v6->sin6_port = htons((uint16_t)port);
        p->ai.ai_family = AF_INET6;
        p->ai.ai_addrlen = sizeof *v6;
    } else {
        static int said;          /* once: zenoh-pico's open is retried until --wait */
        free(p);
        if (!said++)
            fprintf(stderr, "cornet_c_agent: error: endpoint host '%s' is not an IP address: this statically linked "
                "program does not resolve names (give the address, or build with -DCORNET_STATIC=OFF)\n",
                    node);
        return EAI_NONAME;
    }
    p->ai.ai_socktype = hints ? hints->ai_socktype : 0;
    p->ai.ai_protocol = hints ? hints->ai_protocol : 0;
    p->ai.ai_flags = hints ? hints->ai_flags : 0;
    p->ai.ai_addr = (struct sockaddr *)&p->sa;
    *res = &p->ai;
    return 0;
}

void __wrap_freeaddrinfo(struct addrinfo *ai)
{
    free(ai);     /* one cornet_ai, its addrinfo first */
}
