/* A minimal JSON reader for the host tools: one object per line, integers, booleans, strings, arrays.
 *
 * Parses into a caller-provided node pool (no allocation). Numbers must be integers (the protocol's
 * JSON form, drivers/ioboard/codec_json.py, has no others). Host only: not part of the firmware.
 */
#ifndef IOB_JSON_H
#define IOB_JSON_H

#include <stddef.h>

typedef enum { JSON_OBJECT, JSON_ARRAY, JSON_STRING, JSON_INTEGER, JSON_TRUE, JSON_FALSE, JSON_NULL } json_kind_t;

typedef struct {
    json_kind_t kind;
    const char *text; /* JSON_STRING: first character after the quote (no escapes are decoded) */
    size_t length;    /* JSON_STRING: characters; JSON_OBJECT: members; JSON_ARRAY: elements */
    long long integer;
    int first_child;  /* object: key, value, key, value …; array: elements; -1 if none */
    int next;         /* next sibling, -1 if last */
} json_node_t;

/* Parse ``text`` (NUL-terminated) into ``nodes`` (``cap`` of them); returns the node count (root = 0),
 * or -1 on a syntax error or when the pool is too small. */
int json_parse(const char *text, json_node_t *nodes, int cap);

/* The value of member ``key`` of object node ``object``, or -1. */
int json_member(const json_node_t *nodes, int object, const char *key);

/* Whether string node ``i`` equals ``s``. */
int json_string_is(const json_node_t *nodes, int i, const char *s);

#endif
