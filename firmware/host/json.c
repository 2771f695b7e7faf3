/* A minimal JSON reader (json.h). */
#include "json.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const char *p;
    json_node_t *nodes;
    int cap, count;
} parser_t;

static void skip_space(parser_t *ps)
{
    while (*ps->p == ' ' || *ps->p == '\t' || *ps->p == '\n' || *ps->p == '\r') ps->p++;
}

static int new_node(parser_t *ps, json_kind_t kind)
{
    json_node_t *n;
    if (ps->count >= ps->cap) return -1;
    n = &ps->nodes[ps->count];
    n->kind = kind;
    n->text = NULL;
    n->length = 0;
    n->integer = 0;
    n->first_child = -1;
    n->next = -1;
    return ps->count++;
}

static int parse_value(parser_t *ps);

static int parse_string(parser_t *ps)
{
    int i = new_node(ps, JSON_STRING);
    const char *start;
    if (i < 0) return -1;
    start = ++ps->p; /* past the quote */
    while (*ps->p && *ps->p != '"') {
        if (*ps->p == '\\') {
            if (!ps->p[1]) return -1;
            ps->p++;
        }
        ps->p++;
    }
    if (*ps->p != '"') return -1;
    ps->nodes[i].text = start;
    ps->nodes[i].length = (size_t)(ps->p - start);
    ps->p++;
    return i;
}

/* Elements of an array or members of an object (``object``: key ':' value pairs) up to ``close``. */
static int parse_children(parser_t *ps, int parent, char close, int object)
{
    int last = -1;
    ps->p++;
    skip_space(ps);
    if (*ps->p == close) {
        ps->p++;
        return parent;
    }
    for (;;) {
        int child;
        skip_space(ps);
        if (object) {
            int value;
            if (*ps->p != '"' || (child = parse_string(ps)) < 0) return -1;
            skip_space(ps);
            if (*ps->p++ != ':') return -1;
            if ((value = parse_value(ps)) < 0) return -1;
            ps->nodes[child].next = value;
            if (last < 0) ps->nodes[parent].first_child = child; else ps->nodes[last].next = child;
            last = value;
        } else {
            if ((child = parse_value(ps)) < 0) return -1;
            if (last < 0) ps->nodes[parent].first_child = child; else ps->nodes[last].next = child;
            last = child;
        }
        ps->nodes[parent].length++;
        skip_space(ps);
        if (*ps->p == ',') {
            ps->p++;
            continue;
        }
        if (*ps->p != close) return -1;
        ps->p++;
        return parent;
    }
}

static int parse_literal(parser_t *ps, const char *word, json_kind_t kind)
{
    size_t n = strlen(word);
    if (strncmp(ps->p, word, n) != 0) return -1;
    ps->p += n;
    return new_node(ps, kind);
}

static int parse_value(parser_t *ps)
{
    int i;
    skip_space(ps);
    switch (*ps->p) {
    case '{':
        return (i = new_node(ps, JSON_OBJECT)) < 0 ? -1 : parse_children(ps, i, '}', 1);
    case '[':
        return (i = new_node(ps, JSON_ARRAY)) < 0 ? -1 : parse_children(ps, i, ']', 0);
    case '"':
        return parse_string(ps);
    case 't':
        return parse_literal(ps, "true", JSON_TRUE);
    case 'f':
        return parse_literal(ps, "false", JSON_FALSE);
    case 'n':
        return parse_literal(ps, "null", JSON_NULL);
    default: {
        char *end;
        long long v;
        errno = 0;
        v = strtoll(ps->p, &end, 10);
        if (end == ps->p || errno == ERANGE || *end == '.' || *end == 'e' || *end == 'E') return -1;
        if ((i = new_node(ps, JSON_INTEGER)) < 0) return -1;
        ps->nodes[i].integer = v;
        ps->p = end;
        return i;
    }
    }
}

int json_parse(const char *text, json_node_t *nodes, int cap)
{
    parser_t ps;
    ps.p = text;
    ps.nodes = nodes;
    ps.cap = cap;
    ps.count = 0;
    if (parse_value(&ps) != 0) return -1;
    skip_space(&ps);
    return *ps.p ? -1 : ps.count;
}

int json_string_is(const json_node_t *nodes, int i, const char *s)
{
    return nodes[i].kind == JSON_STRING && nodes[i].length == strlen(s) && strncmp(nodes[i].text, s, nodes[i].length) == 0;
}

int json_member(const json_node_t *nodes, int object, const char *key)
{
    int k;
    if (nodes[object].kind != JSON_OBJECT) return -1;
    for (k = nodes[object].first_child; k >= 0; k = nodes[nodes[k].next].next) {
        if (json_string_is(nodes, k, key)) return nodes[k].next;
    }
    return -1;
}
