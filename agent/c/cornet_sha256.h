/* SHA-256 (FIPS 180-4) of a byte string, for the bundle check: no allocation. */
#ifndef CORNET_SHA256_H
#define CORNET_SHA256_H
#include <stddef.h>
#include <stdint.h>
void cornet_sha256(const uint8_t *data, size_t len, uint8_t out[32]);
/* lower-case hex of the digest into hex[65] */
void cornet_sha256_hex(const uint8_t *data, size_t len, char hex[65]);
#endif
