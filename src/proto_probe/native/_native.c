/* proto_probe._native: the recorder's per-frame work in C.  Pure: no IO, no clocks, no state.
 *
 * The recording proxy decodes every frame it relays, checks that its payload is JSON and packs
 * it into the MCAP chunk in progress: in Python that work, at full relay speed, is more than one
 * core (docs/performance.md).  This module does the common case, a run of whole,
 * valid frames, in one call:
 *
 *   add_frames(data, pos, table, raw_channel, max_payload, log_time, seq, chunk, indexes, chunk_size)
 *       -> (pos, count, status, command)
 *
 * From ``pos``, while ``data`` holds a whole frame with the sync bytes, a length within
 * ``max_payload``, the right CRC, a command word whose channel ``table`` knows (a uint16 per
 * command word, native byte order; 0 = none yet) and a payload that is certainly JSON (or
 * empty, recorded as "{}"), it appends an MCAP Message record to ``chunk`` (a bytearray:
 * opcode, record length, channel, sequence, log time, publish time = log time, data): its
 * payload on the command's channel, preceded, if ``raw_channel`` is not 0, by the frame's wire
 * bytes on that channel; each with its (log time, offset) entry in ``indexes[channel]`` (a
 * bytearray of little-endian uint64 pairs, the body of the channel's Message Index record).  It stops at the first frame it does not
 * handle, and says why (status):
 *
 *   DONE     every byte of data was a handled frame
 *   MORE     data ends inside a plausible frame (sync, and length within the limit)
 *   SLOW     the bytes at pos are not a valid frame (no sync, length over the limit, CRC)
 *   CHANNEL  a valid frame whose command (returned) has no channel in table yet
 *   CHECK    a valid frame whose payload this validator is not sure of (Python decides)
 *   FULL     the chunk reached chunk_size with the last frame added
 *
 * The caller handles that case in Python and calls again; the output is byte for byte what
 * the Python path writes for the same frames.
 *
 * json_valid(data) -> bool: True only when the bytes are certainly a UTF-8 JSON text that
 * Python's strict decoder (no NaN/Infinity) accepts; False means "not certain" (invalid, or a
 * corner this validator leaves to Python: integers of more than 18 digits, nesting deeper
 * than 256 levels).  crc32(data, value=0): zlib's CRC-32.
 *
 * pcap_scan(data, pos, big_endian, nano, linktype, out) -> pos: the records of a classic pcap
 * file (``data`` holds bytes of it from a record boundary ``pos``), for `capture.pcap`.  For each
 * whole record (16-byte header and ``caplen`` bytes, ``caplen`` at most PCAP_MAX_CAPLEN) it
 * appends to the list ``out`` either the TCP segment of an Ethernet / IPv4 / TCP packet,
 * ``(t, src, sport, dst, dport, seq, ack, flags, payload)`` exactly as `capture.pcap.tcp_segment`
 * makes it, or, for any other packet, ``(t, linktype, data)`` for the Python path.  It stops
 * before a record that is not whole in ``data`` or claims more than PCAP_MAX_CAPLEN bytes (the
 * Python reader takes it from there) and returns where it stopped.
 *
 * fill(cls, *values) -> an instance of ``cls`` whose slots hold ``values`` in order, made
 * without calling ``__init__`` (a frozen dataclass's sets every field through
 * ``object.__setattr__``: most of the cost of a record, a frame or a message).  ``cls`` must be a
 * class of a class statement deriving from object directly whose storage is exactly the object
 * slots ``__slots__`` names, each its own member (a ``dataclass(slots=True)``: values in its
 * fields' order); the layout is checked once and remembered by the class's identity.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <stdint.h>
#include <string.h>
#if defined(__SSE2__) && defined(__GNUC__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_CLMUL 1
#endif

enum { DONE = 0, MORE = 1, SLOW = 2, CHANNEL = 3, CHECK = 4, FULL = 5 };

#define HEADER 6
#define OVERHEAD 10
#define MESSAGE_HEAD 31 /* opcode 1, length 8, channel 2, sequence 4, log time 8, publish time 8 */
#define MAX_DEPTH 256
#define MAX_INT_DIGITS 18

/* -- CRC-32 (zlib's: reflected, polynomial 0xEDB88320), slicing by 8 -------------------- */

static uint32_t crc_table[8][256];
static int use_clmul = 0; /* the CPU has PCLMULQDQ and SSE4.1 */

static void crc_init(void) {
#ifdef HAVE_CLMUL
    __builtin_cpu_init();
    use_clmul = __builtin_cpu_supports("pclmul") && __builtin_cpu_supports("sse4.1");
#endif
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
        crc_table[0][i] = c;
    }
    for (uint32_t i = 0; i < 256; i++)
        for (int t = 1; t < 8; t++) crc_table[t][i] = (crc_table[t - 1][i] >> 8) ^ crc_table[0][crc_table[t - 1][i] & 0xFF];
}

static inline uint32_t load_le32(const unsigned char *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint32_t crc32_table(uint32_t crc, const unsigned char *p, size_t n) {
    crc = ~crc;
    while (n && ((uintptr_t)p & 7)) {
        crc = (crc >> 8) ^ crc_table[0][(crc ^ *p++) & 0xFF];
        n--;
    }
    while (n >= 8) {
        uint32_t a = load_le32(p) ^ crc, b = load_le32(p + 4);
        crc = crc_table[7][a & 0xFF] ^ crc_table[6][(a >> 8) & 0xFF] ^ crc_table[5][(a >> 16) & 0xFF] ^
              crc_table[4][a >> 24] ^ crc_table[3][b & 0xFF] ^ crc_table[2][(b >> 8) & 0xFF] ^
              crc_table[1][(b >> 16) & 0xFF] ^ crc_table[0][b >> 24];
        p += 8;
        n -= 8;
    }
    while (n--) crc = (crc >> 8) ^ crc_table[0][(crc ^ *p++) & 0xFF];
    return ~crc;
}


#ifdef HAVE_CLMUL
/* Carry-less multiplication folding (Intel, "Fast CRC Computation for Generic Polynomials
   Using PCLMULQDQ Instruction", 2009): 64 bytes at a time, then 16, then a Barrett reduction.
   ``crc`` comes in and goes out inverted; n >= 64 and a multiple of 16. */
__attribute__((target("pclmul,sse4.1"))) static uint32_t crc32_clmul(uint32_t crc, const unsigned char *p,
                                                                     size_t n) {
    const __m128i k1k2 = _mm_set_epi64x(0x01c6e41596, 0x0154442bd4);
    const __m128i k3k4 = _mm_set_epi64x(0x00ccaa009e, 0x01751997d0);
    const __m128i k5k0 = _mm_set_epi64x(0, 0x0163cd6124);
    const __m128i poly = _mm_set_epi64x(0x01f7011641, 0x01db710641);
    __m128i x0, x1, x2, x3, x4, x5, x6, x7, x8;
    x1 = _mm_loadu_si128((const __m128i *)(p + 0x00));
    x2 = _mm_loadu_si128((const __m128i *)(p + 0x10));
    x3 = _mm_loadu_si128((const __m128i *)(p + 0x20));
    x4 = _mm_loadu_si128((const __m128i *)(p + 0x30));
    x1 = _mm_xor_si128(x1, _mm_cvtsi32_si128((int)crc));
    x0 = k1k2;
    p += 64;
    n -= 64;
    while (n >= 64) {
        x5 = _mm_clmulepi64_si128(x1, x0, 0x00);
        x6 = _mm_clmulepi64_si128(x2, x0, 0x00);
        x7 = _mm_clmulepi64_si128(x3, x0, 0x00);
        x8 = _mm_clmulepi64_si128(x4, x0, 0x00);
        x1 = _mm_clmulepi64_si128(x1, x0, 0x11);
        x2 = _mm_clmulepi64_si128(x2, x0, 0x11);
        x3 = _mm_clmulepi64_si128(x3, x0, 0x11);
        x4 = _mm_clmulepi64_si128(x4, x0, 0x11);
        x1 = _mm_xor_si128(_mm_xor_si128(x1, x5), _mm_loadu_si128((const __m128i *)(p + 0x00)));
        x2 = _mm_xor_si128(_mm_xor_si128(x2, x6), _mm_loadu_si128((const __m128i *)(p + 0x10)));
        x3 = _mm_xor_si128(_mm_xor_si128(x3, x7), _mm_loadu_si128((const __m128i *)(p + 0x20)));
        x4 = _mm_xor_si128(_mm_xor_si128(x4, x8), _mm_loadu_si128((const __m128i *)(p + 0x30)));
        p += 64;
        n -= 64;
    }
    x0 = k3k4;
    x5 = _mm_clmulepi64_si128(x1, x0, 0x00);
    x1 = _mm_clmulepi64_si128(x1, x0, 0x11);
    x1 = _mm_xor_si128(_mm_xor_si128(x1, x2), x5);
    x5 = _mm_clmulepi64_si128(x1, x0, 0x00);
    x1 = _mm_clmulepi64_si128(x1, x0, 0x11);
    x1 = _mm_xor_si128(_mm_xor_si128(x1, x3), x5);
    x5 = _mm_clmulepi64_si128(x1, x0, 0x00);
    x1 = _mm_clmulepi64_si128(x1, x0, 0x11);
    x1 = _mm_xor_si128(_mm_xor_si128(x1, x4), x5);
    while (n >= 16) {
        x2 = _mm_loadu_si128((const __m128i *)p);
        x5 = _mm_clmulepi64_si128(x1, x0, 0x00);
        x1 = _mm_clmulepi64_si128(x1, x0, 0x11);
        x1 = _mm_xor_si128(_mm_xor_si128(x1, x2), x5);
        p += 16;
        n -= 16;
    }
    /* 128 bits to 64 */
    x2 = _mm_clmulepi64_si128(x1, x0, 0x10);
    x3 = _mm_setr_epi32(~0, 0, ~0, 0);
    x1 = _mm_srli_si128(x1, 8);
    x1 = _mm_xor_si128(x1, x2);
    x0 = k5k0;
    x2 = _mm_srli_si128(x1, 4);
    x1 = _mm_and_si128(x1, x3);
    x1 = _mm_clmulepi64_si128(x1, x0, 0x00);
    x1 = _mm_xor_si128(x1, x2);
    /* Barrett reduction to 32 bits */
    x0 = poly;
    x2 = _mm_and_si128(x1, x3);
    x2 = _mm_clmulepi64_si128(x2, x0, 0x10);
    x2 = _mm_and_si128(x2, x3);
    x2 = _mm_clmulepi64_si128(x2, x0, 0x00);
    x1 = _mm_xor_si128(x1, x2);
    return (uint32_t)_mm_extract_epi32(x1, 1);
}
#endif


static uint32_t crc32_update(uint32_t crc, const unsigned char *p, size_t n) {
#ifdef HAVE_CLMUL
    if (use_clmul && n >= 64) {
        size_t bulk = n & ~(size_t)15;
        crc = ~crc32_clmul(~crc, p, bulk);
        p += bulk;
        n -= bulk;
    }
#endif
    return n ? crc32_table(crc, p, n) : crc;
}

/* -- JSON: certainly valid, or not certain ----------------------------------------------- */

/* byte classes: 1 = plain string byte (printable ASCII but '"' and '\\'), 2 = JSON whitespace,
   4 = digit */
static unsigned char cls[256];

static void cls_init(void) {
    for (int c = 0x20; c < 0x80; c++) cls[c] = 1;
    cls['"'] = 0;
    cls['\\'] = 0;
    cls[' '] = 1 | 2;
    cls['\t'] = 2;
    cls['\n'] = 2;
    cls['\r'] = 2;
    for (int c = '0'; c <= '9'; c++) cls[c] |= 4;
}

#define IS_WS(c) (cls[(unsigned char)(c)] & 2)
#define IS_DIGIT(c) (cls[(unsigned char)(c)] & 4)

static inline const unsigned char *skip_ws(const unsigned char *s, const unsigned char *e) {
    while (s < e && IS_WS(*s)) s++;
    return s;
}

static inline int is_hex(unsigned char c) {
    return (c >= '0' && c <= '9') || ((c | 0x20) >= 'a' && (c | 0x20) <= 'f');
}

/* One UTF-8 sequence at s (its lead byte >= 0x80), as Python's strict decoder accepts it:
   no overlong forms, no surrogates, nothing beyond U+10FFFF.  Returns the byte after it. */
static const unsigned char *utf8_seq(const unsigned char *s, const unsigned char *e) {
    unsigned char c = s[0];
    if (c >= 0xC2 && c <= 0xDF) {
        if (e - s < 2 || (s[1] & 0xC0) != 0x80) return NULL;
        return s + 2;
    }
    if (c >= 0xE0 && c <= 0xEF) {
        if (e - s < 3 || (s[1] & 0xC0) != 0x80 || (s[2] & 0xC0) != 0x80) return NULL;
        if (c == 0xE0 && s[1] < 0xA0) return NULL; /* overlong */
        if (c == 0xED && s[1] > 0x9F) return NULL; /* surrogate */
        return s + 3;
    }
    if (c >= 0xF0 && c <= 0xF4) {
        if (e - s < 4 || (s[1] & 0xC0) != 0x80 || (s[2] & 0xC0) != 0x80 || (s[3] & 0xC0) != 0x80) return NULL;
        if (c == 0xF0 && s[1] < 0x90) return NULL; /* overlong */
        if (c == 0xF4 && s[1] > 0x8F) return NULL; /* beyond U+10FFFF */
        return s + 4;
    }
    return NULL;
}

/* The rest of a string after its opening quote; returns the byte after the closing quote. */
static const unsigned char *json_string(const unsigned char *s, const unsigned char *e) {
    for (;;) {
#if defined(__SSE2__) && defined(__GNUC__)
        /* 16 plain bytes at a time: none is '"', '\\', a control character or >= 0x80 (signed < 0x20) */
        const __m128i quote = _mm_set1_epi8('"'), backslash = _mm_set1_epi8('\\'), space = _mm_set1_epi8(0x20);
        while (e - s >= 16) {
            __m128i v = _mm_loadu_si128((const __m128i *)s);
            __m128i stop = _mm_or_si128(_mm_or_si128(_mm_cmpeq_epi8(v, quote), _mm_cmpeq_epi8(v, backslash)),
                                        _mm_cmplt_epi8(v, space));
            int m = _mm_movemask_epi8(stop);
            if (m) {
                s += __builtin_ctz((unsigned)m);
                break;
            }
            s += 16;
        }
#endif
        while (e - s >= 4 && (cls[s[0]] & cls[s[1]] & cls[s[2]] & cls[s[3]] & 1)) s += 4;
        while (s < e && (cls[*s] & 1)) s++;
        if (s >= e) return NULL;
        unsigned char c = *s;
        if (c == '"') return s + 1;
        if (c == '\\') {
            if (e - s < 2) return NULL;
            switch (s[1]) {
            case '"': case '\\': case '/': case 'b': case 'f': case 'n': case 'r': case 't':
                s += 2;
                break;
            case 'u':
                if (e - s < 6 || !is_hex(s[2]) || !is_hex(s[3]) || !is_hex(s[4]) || !is_hex(s[5])) return NULL;
                s += 6;
                break;
            default:
                return NULL;
            }
        } else if (c >= 0x80) {
            s = utf8_seq(s, e);
            if (s == NULL) return NULL;
        } else {
            return NULL; /* a control character: not allowed in a string */
        }
    }
}

/* -?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][-+]?[0-9]+)? ; an integer of more than MAX_INT_DIGITS
   digits is left to Python (its int() has a digit limit of its own). */
static const unsigned char *json_number(const unsigned char *s, const unsigned char *e) {
    if (*s == '-') s++;
    if (s >= e) return NULL;
    const unsigned char *digits = s;
    if (*s == '0') {
        s++;
    } else if (*s >= '1' && *s <= '9') {
        while (s < e && IS_DIGIT(*s)) s++;
    } else {
        return NULL;
    }
    int integer = 1;
    if (s < e && *s == '.') {
        s++;
        if (s >= e || !IS_DIGIT(*s)) return NULL;
        while (s < e && IS_DIGIT(*s)) s++;
        integer = 0;
    }
    if (s < e && (*s | 0x20) == 'e') {
        s++;
        if (s < e && (*s == '+' || *s == '-')) s++;
        if (s >= e || !IS_DIGIT(*s)) return NULL;
        while (s < e && IS_DIGIT(*s)) s++;
        integer = 0;
    }
    if (integer && s - digits > MAX_INT_DIGITS) return NULL;
    return s;
}

static inline const unsigned char *literal(const unsigned char *s, const unsigned char *e, const char *word,
                                           size_t n) {
    if ((size_t)(e - s) < n || memcmp(s, word, n) != 0) return NULL;
    return s + n;
}

/* -- arrays of numbers, 64 bytes at a time ------------------------------------------------

   Large payloads are mostly arrays of numbers ("[[0.731, 1.731, ...], ...]"), where checking one
   byte after the other is bound by each step waiting for the one before.  number_run checks
   such a run a block of 64 bytes at once: every byte classified (SSE2), then the grammar as
   conditions on each byte and its neighbours, over bit masks:

     alphabet   digits . - , space [ ]  (anything else, e.g. an exponent, a string, a newline:
                the block is not checked here)
     tokens     a run of digits . - is a number: '-' only first and followed by a digit, '.'
                between digits and once (the digits after a '.' do not end in another '.'), no
                leading zero before a digit, a token starts after ',' ', ' or '['
     separators ',' after a digit or ']', then a value, '[' or one space; a space only after a
                ','; '[' after ',' ', ' or '[', then a value, '[' or ']'; ']' after a digit, ']'
                or '[', then ',' or ']'
     depth      '[' and ']' in order: never closing the array the run started in (its closing
                ']' is left to the byte-wise parser), never deeper than MAX_DEPTH
     integers   no run of more than MAX_INT_DIGITS digits (left to the byte-wise parser)

   A block is accepted only with the byte after it at hand (the conditions look one byte ahead).
   The run ends at the first block not accepted; it returns the position after the last ',' of
   the accepted blocks, where the byte-wise parser resumes (expecting a value, in an array),
   with *rel the change of array depth up to there, and *tried the end of the block that was
   not accepted (not worth trying again before it).  Anything it does not accept is left to
   the byte-wise parser, so it only ever makes the check faster, never different. */

#if defined(__SSE2__) && defined(__GNUC__)
#define HAVE_RUN 1

enum { K_D = 1, K_P = 2, K_M = 4, K_C = 8, K_W = 16, K_O = 32, K_X = 64, K_Z = 128 };
static unsigned char kind[256];

static void kind_init(void) {
    for (int c = '0'; c <= '9'; c++) kind[c] = K_D;
    kind['0'] |= K_Z;
    kind['.'] = K_P;
    kind['-'] = K_M;
    kind[','] = K_C;
    kind[' '] = K_W;
    kind['['] = K_O;
    kind[']'] = K_X;
}

static inline uint64_t eq64(const __m128i *v, char c) {
    __m128i k = _mm_set1_epi8(c);
    return (uint64_t)(uint16_t)_mm_movemask_epi8(_mm_cmpeq_epi8(v[0], k))
           | (uint64_t)(uint16_t)_mm_movemask_epi8(_mm_cmpeq_epi8(v[1], k)) << 16
           | (uint64_t)(uint16_t)_mm_movemask_epi8(_mm_cmpeq_epi8(v[2], k)) << 32
           | (uint64_t)(uint16_t)_mm_movemask_epi8(_mm_cmpeq_epi8(v[3], k)) << 48;
}

static inline uint64_t digits64(const __m128i *v) {
    __m128i lo = _mm_set1_epi8('0'), hi = _mm_set1_epi8('9');
    uint64_t m = 0;
    for (int i = 0; i < 4; i++) {
        __m128i in = _mm_and_si128(_mm_cmpeq_epi8(_mm_max_epu8(v[i], lo), v[i]),
                                   _mm_cmpeq_epi8(_mm_min_epu8(v[i], hi), v[i]));
        m |= (uint64_t)(uint16_t)_mm_movemask_epi8(in) << (16 * i);
    }
    return m;
}

static const unsigned char *number_run(const unsigned char *s, const unsigned char *e, int floor, int room,
                                       int *rel_out, const unsigned char **tried) {
    const uint64_t top = 1ULL << 63;
    const unsigned char *resume = s;
    int rel = 0, resume_rel = 0;
    /* the byte before the run counts as a ',': a value comes next */
    uint64_t lD = 0, lP = 0, lM = 0, lC = top, lW = 0, lO = 0, lX = 0;
    uint64_t carry = 0; /* the digits after a '.' go on into the next block */
    int run = 0;        /* digits at the end of the blocks so far */
    while (e - s > 64) {
        __m128i v[4];
        for (int i = 0; i < 4; i++) v[i] = _mm_loadu_si128((const __m128i *)(s + 16 * i));
        uint64_t D = digits64(v), P = eq64(v, '.'), M = eq64(v, '-'), C = eq64(v, ','), W = eq64(v, ' ');
        uint64_t O = eq64(v, '['), X = eq64(v, ']'), Z = eq64(v, '0');
        uint64_t T = D | P | M;
        if ((T | C | W | O | X) != ~0ULL) break;
        unsigned next = kind[s[64]];
#define PREV(m, l) (((m) << 1) | ((l) >> 63))
#define NEXT(m, k) (((m) >> 1) | ((next & (k)) ? top : 0))
        uint64_t pD = PREV(D, lD), pP = PREV(P, lP), pM = PREV(M, lM), pC = PREV(C, lC), pW = PREV(W, lW);
        uint64_t pO = PREV(O, lO), pX = PREV(X, lX), pT = pD | pP | pM;
        uint64_t nD = NEXT(D, K_D), nM = NEXT(M, K_M), nC = NEXT(C, K_C), nW = NEXT(W, K_W);
        uint64_t nO = NEXT(O, K_O), nX = NEXT(X, K_X);
#undef PREV
#undef NEXT
        uint64_t bad = (P & ~pD) | (P & ~nD) | (M & ~nD) | (M & pT) | (Z & ~(pD | pP) & nD)
                       | (T & ~pT & ~(pC | pW | pO))
                       | (C & ~(pD | pX)) | (C & ~(nD | nM | nO | nW))
                       | (W & ~pC) | (W & ~(nD | nM | nO))
                       | (O & ~(pC | pW | pO)) | (O & ~(nD | nM | nO | nX))
                       | (X & ~(pD | pX | pO)) | (X & ~(nC | nX));
        /* a second '.' in a token: add a bit after each '.' to the digits; it carries through the
           digits after the '.' and lands on the byte after them, which must not be a '.' */
        uint64_t after = (P << 1) | (lP >> 63), sum, sum2;
        uint64_t over = __builtin_add_overflow(D, after, &sum);
        over |= __builtin_add_overflow(sum, carry, &sum2);
        bad |= sum2 & ~D & P;
        /* runs of digits: longer than MAX_INT_DIGITS anywhere (within the block, or on from the last) */
        uint64_t r = D & (D >> 1);
        r &= r >> 2;
        r &= r >> 4;
        r &= r >> 8; /* 16 digits from here */
        bad |= r & (D >> 16) & (D >> 17) & (D >> 18);
        int lead = D == ~0ULL ? 64 : __builtin_ctzll(~D);
        if (run + lead > MAX_INT_DIGITS) break;
        if (bad) break;
        int last = C ? 63 - __builtin_clzll(C) : -1; /* the block's last ',' */
        int depth = rel, at_last = rel, ok = 1;
        for (uint64_t b = O | X; b; b &= b - 1) {
            int i = __builtin_ctzll(b);
            if ((O >> i) & 1) {
                if (++depth > room) ok = 0;
            } else if (--depth < floor) {
                ok = 0;
            }
            if (i < last) at_last = depth; /* the depth at the ',' */
        }
        if (!ok) break;
        if (last >= 0) {
            resume = s + last + 1;
            resume_rel = at_last;
        }
        rel = depth;
        run = D == ~0ULL ? run + 64 : __builtin_clzll(~D);
        carry = over;
        lD = D, lP = P, lM = M, lC = C, lW = W, lO = O, lX = X;
        s += 64;
    }
    *tried = e - s > 64 ? s + 64 : e;
    *rel_out = resume_rel;
    return resume;
}
#endif

static int json_valid_bytes(const unsigned char *s, const unsigned char *e) {
    unsigned char stack[MAX_DEPTH];
    int depth = 0;
#ifdef HAVE_RUN
    const unsigned char *tried = s; /* number_run is not tried again before this */
#endif
    s = skip_ws(s, e);
value:
    if (s >= e) return 0;
#ifdef HAVE_RUN
    if (s >= tried && depth && stack[depth - 1] == ']' && (IS_DIGIT(*s) || *s == '-' || *s == '[')) {
        int open = 0; /* arrays open at the top of the stack: the run may close all but the last */
        while (open < depth && stack[depth - 1 - open] == ']') open++;
        int rel;
        const unsigned char *to = number_run(s, e, 1 - open, MAX_DEPTH - depth, &rel, &tried);
        if (to != s) {
            for (; rel > 0; rel--) stack[depth++] = ']';
            depth += rel;
            s = skip_ws(to, e);
            if (s >= e) return 0;
        }
    }
#endif
    switch (*s) {
    case '{':
    case '[': {
        unsigned char close = *s == '{' ? '}' : ']';
        s = skip_ws(s + 1, e);
        if (s < e && *s == close) {
            s++;
            goto after;
        }
        if (depth == MAX_DEPTH) return 0;
        stack[depth++] = close;
        if (close == '}') goto key;
        goto value;
    }
    case '"':
        s = json_string(s + 1, e);
        break;
    case 't':
        s = literal(s, e, "true", 4);
        break;
    case 'f':
        s = literal(s, e, "false", 5);
        break;
    case 'n':
        s = literal(s, e, "null", 4);
        break;
    default:
        if (*s == '-' || IS_DIGIT(*s)) {
            s = json_number(s, e);
            break;
        }
        return 0;
    }
    if (s == NULL) return 0;
after:
    s = skip_ws(s, e);
    if (depth == 0) return s == e;
    if (s >= e) return 0;
    if (*s == ',') {
        s = skip_ws(s + 1, e);
        if (stack[depth - 1] == '}') goto key;
        goto value;
    }
    if (*s == stack[depth - 1]) {
        s++;
        depth--;
        goto after;
    }
    return 0;
key:
    if (s >= e || *s != '"') return 0;
    s = json_string(s + 1, e);
    if (s == NULL) return 0;
    s = skip_ws(s, e);
    if (s >= e || *s != ':') return 0;
    s = skip_ws(s + 1, e);
    goto value;
}

/* -- frames into the chunk --------------------------------------------------------------- */

static inline void put_le16(unsigned char *p, uint16_t v) {
    p[0] = (unsigned char)v;
    p[1] = (unsigned char)(v >> 8);
}
static inline void put_le32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static inline void put_le64(unsigned char *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static int append(PyObject *array, Py_ssize_t n, unsigned char **out) {
    Py_ssize_t size = PyByteArray_GET_SIZE(array);
    if (PyByteArray_Resize(array, size + n) < 0) return -1;
    *out = (unsigned char *)PyByteArray_AS_STRING(array) + size;
    return 0;
}

/* One Message record (and its index entry) at the end of the chunk. */
static int add_message(PyObject *chunk, PyObject *index, uint16_t channel, uint32_t seq, uint64_t log_time,
                       const unsigned char *data, size_t size) {
    Py_ssize_t offset = PyByteArray_GET_SIZE(chunk);
    unsigned char *m, *ix;
    if (append(chunk, MESSAGE_HEAD + (Py_ssize_t)size, &m) < 0) return -1;
    m[0] = 0x05;
    put_le64(m + 1, 2 + 4 + 8 + 8 + size);
    put_le16(m + 9, channel);
    put_le32(m + 11, seq);
    put_le64(m + 15, log_time);
    put_le64(m + 23, log_time);
    memcpy(m + MESSAGE_HEAD, data, size);
    if (append(index, 16, &ix) < 0) return -1;
    put_le64(ix, log_time);
    put_le64(ix + 8, (uint64_t)offset);
    return 0;
}

static int is_index(PyObject *indexes, unsigned int channel) {
    return channel != 0 && (Py_ssize_t)channel < PyList_GET_SIZE(indexes) &&
           PyByteArray_Check(PyList_GET_ITEM(indexes, channel));
}

static PyObject *add_frames(PyObject *self, PyObject *args) {
    Py_buffer data, table;
    Py_ssize_t pos, chunk_size;
    unsigned int raw_channel;
    int max_payload;
    unsigned long long log_time, seq;
    PyObject *chunk, *indexes;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*ny*IiKKO!O!n", &data, &pos, &table, &raw_channel, &max_payload, &log_time,
                          &seq, &PyByteArray_Type, &chunk, &PyList_Type, &indexes, &chunk_size))
        return NULL;
    PyObject *result = NULL;
    if (table.len != 65536 * 2) {
        PyErr_SetString(PyExc_ValueError, "table must hold 65536 uint16 channel ids");
        goto out;
    }
    if (pos < 0 || pos > data.len) {
        PyErr_SetString(PyExc_ValueError, "pos out of range");
        goto out;
    }
    if (raw_channel > 0xFFFF || (raw_channel != 0 && !is_index(indexes, raw_channel))) {
        PyErr_SetString(PyExc_ValueError, "raw_channel must be 0 or a channel with its index in indexes");
        goto out;
    }
    const unsigned char *buf = (const unsigned char *)data.buf;
    const uint16_t *channels = (const uint16_t *)table.buf;
    Py_ssize_t n = data.len, count = 0;
    PyObject *raw_index = raw_channel ? PyList_GET_ITEM(indexes, raw_channel) : NULL;
    int status = DONE;
    unsigned int command = 0;
    while (pos < n) {
        const unsigned char *f = buf + pos;
        Py_ssize_t left = n - pos;
        if (f[0] != 'N' || (left > 1 && f[1] != 'f')) {
            status = SLOW;
            break;
        }
        if (left < HEADER) {
            status = MORE;
            break;
        }
        unsigned int length = ((unsigned int)f[2] << 8) | f[3];
        if ((int)length > max_payload) {
            status = SLOW;
            break;
        }
        if (left < (Py_ssize_t)(OVERHEAD + length)) {
            status = MORE;
            break;
        }
        uint32_t crc = ((uint32_t)f[HEADER + length] << 24) | ((uint32_t)f[HEADER + length + 1] << 16) |
                       ((uint32_t)f[HEADER + length + 2] << 8) | f[HEADER + length + 3];
        if (crc32_update(0, f + 2, 4 + length) != crc) {
            status = SLOW;
            break;
        }
        command = ((unsigned int)f[4] << 8) | f[5];
        uint16_t channel = channels[command];
        if (!is_index(indexes, channel)) {
            status = CHANNEL;
            break;
        }
        const unsigned char *payload = f + HEADER;
        size_t size = length;
        if (length == 0) {
            payload = (const unsigned char *)"{}";
            size = 2;
        } else if (!json_valid_bytes(payload, payload + length)) {
            status = CHECK;
            break;
        }
        if ((raw_index != NULL &&
             add_message(chunk, raw_index, (uint16_t)raw_channel, (uint32_t)seq, log_time, f, OVERHEAD + length) < 0) ||
            add_message(chunk, PyList_GET_ITEM(indexes, channel), channel, (uint32_t)seq, log_time, payload, size) < 0)
            goto out;
        pos += OVERHEAD + length;
        count++;
        seq++;
        if (PyByteArray_GET_SIZE(chunk) >= chunk_size) {
            status = FULL;
            break;
        }
    }
    result = Py_BuildValue("nnii", pos, count, status, (int)command);
out:
    PyBuffer_Release(&data);
    PyBuffer_Release(&table);
    return result;
}

static PyObject *json_valid(PyObject *self, PyObject *arg) {
    Py_buffer data;
    (void)self;
    if (PyObject_GetBuffer(arg, &data, PyBUF_SIMPLE) < 0) return NULL;
    const unsigned char *s = (const unsigned char *)data.buf;
    int ok = json_valid_bytes(s, s + data.len);
    PyBuffer_Release(&data);
    return PyBool_FromLong(ok);
}

static PyObject *crc32(PyObject *self, PyObject *args) {
    Py_buffer data;
    unsigned int value = 0;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*|I", &data, &value)) return NULL;
    uint32_t crc = crc32_update(value, (const unsigned char *)data.buf, (size_t)data.len);
    PyBuffer_Release(&data);
    return PyLong_FromUnsignedLong(crc);
}

/* -- classic pcap records and their Ethernet / IPv4 / TCP headers ------------------------ */

#define PCAP_MAX_CAPLEN 262140 /* what the Python reader reads of a record in one go (scapy: 4 * 65535) */

static uint32_t get32(const unsigned char *p, int big) {
    return big ? ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3]
               : ((uint32_t)p[3] << 24) | ((uint32_t)p[2] << 16) | ((uint32_t)p[1] << 8) | p[0];
}

static uint32_t be32(const unsigned char *p) { return get32(p, 1); }

/* The segment tuple of an Ethernet / IPv4 / TCP packet (as tcp_segment makes it), NULL with no
 * error set when the packet is anything else (the Python path decides), NULL with an error set
 * when out of memory. */
static PyObject *ipv4_tcp(double t, const unsigned char *d, Py_ssize_t n) {
    if (n < 14 || d[12] != 0x08 || d[13] != 0x00) return NULL;
    Py_ssize_t off = 14;
    if (n < off + 20 || (d[off] >> 4) != 4 || d[off + 9] != 6) return NULL;
    if ((((unsigned)d[off + 6] << 8) | d[off + 7]) & 0x3FFF) return NULL; /* a fragment */
    Py_ssize_t total = ((Py_ssize_t)d[off + 2] << 8) | d[off + 3];
    Py_ssize_t end = total ? off + total : n;
    const unsigned char *src = d + off + 12, *dst = d + off + 16;
    off += (Py_ssize_t)(d[off] & 0x0F) * 4;
    if (n < off + 20) return NULL;
    const unsigned char *tcp = d + off;
    Py_ssize_t start = off + (Py_ssize_t)(tcp[12] >> 4) * 4;
    /* data[start:end] with Python's slice bounds */
    if (end > n) end = n;
    if (start > n) start = n;
    if (end < start) end = start;
    return Py_BuildValue("(dy#Iy#IkkIy#)", t, (const char *)src, (Py_ssize_t)4,
                         ((unsigned)tcp[0] << 8) | tcp[1], (const char *)dst, (Py_ssize_t)4,
                         ((unsigned)tcp[2] << 8) | tcp[3], (unsigned long)be32(tcp + 4), (unsigned long)be32(tcp + 8),
                         (unsigned)tcp[13], (const char *)(d + start), end - start);
}

/* Append a captured packet to ``out``: the segment tuple of an Ethernet / IPv4 / TCP packet, else
 * (t, linktype, data) for the Python path; -1 with an error set when out of memory. */
static int append_packet(PyObject *out, double t, unsigned long linktype, const unsigned char *d, Py_ssize_t n) {
    PyObject *item = linktype == 1 ? ipv4_tcp(t, d, n) : NULL;
    if (item == NULL) {
        if (PyErr_Occurred()) return -1;
        item = Py_BuildValue("(dky#)", t, linktype, (const char *)d, n);
        if (item == NULL) return -1;
    }
    int rc = PyList_Append(out, item);
    Py_DECREF(item);
    return rc;
}

static PyObject *pcap_scan(PyObject *self, PyObject *args) {
    Py_buffer data;
    Py_ssize_t pos;
    int big, nano;
    unsigned int linktype;
    PyObject *out;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nppIO!", &data, &pos, &big, &nano, &linktype, &PyList_Type, &out)) return NULL;
    PyObject *result = NULL;
    if (pos < 0 || pos > data.len) {
        PyErr_SetString(PyExc_ValueError, "pos out of range");
        goto out;
    }
    const unsigned char *buf = (const unsigned char *)data.buf;
    const double scale = nano ? 1e-9 : 1e-6;
    while (data.len - pos >= 16) {
        const unsigned char *h = buf + pos;
        uint32_t caplen = get32(h + 8, big);
        /* an empty record is left to the Python reader, which counts a run of them as damage */
        if (caplen == 0 || caplen > PCAP_MAX_CAPLEN || (Py_ssize_t)caplen > data.len - pos - 16) break;
        /* the same two IEEE operations as the Python reader's sec + usec * scale */
        volatile double frac = (double)get32(h + 4, big) * scale;
        double t = (double)get32(h, big) + frac;
        if (append_packet(out, t, linktype, h + 16, (Py_ssize_t)caplen) < 0) goto out;
        pos += 16 + (Py_ssize_t)caplen;
    }
    result = PyLong_FromSsize_t(pos);
out:
    PyBuffer_Release(&data);
    return result;
}

/* pcapng_scan(data, pos, big_endian, interfaces, out) -> pos: the plain Enhanced Packet Blocks of a
 * pcapng file from ``pos`` (a block boundary), for `capture.pcap`: while ``data`` holds a whole EPB
 * with consistent lengths (a multiple of 4, the trailing copy equal), no options, a described
 * interface (``interfaces``: (link type, tsresol) per interface id, as scapy's reader holds them) and
 * 1 to PCAP_MAX_CAPLEN captured bytes, it appends its packet as pcap_scan does (the segment tuple of an
 * Ethernet / IPv4 / TCP packet, else (t, linktype, data)), the time being scapy's
 * ((tshigh << 32) | tslow) / tsresol; it stops before any other block (scapy's reader takes it). */
static PyObject *pcapng_scan(PyObject *self, PyObject *args) {
    Py_buffer data;
    Py_ssize_t pos;
    int big;
    PyObject *interfaces, *out;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*npO!O!", &data, &pos, &big, &PyList_Type, &interfaces, &PyList_Type, &out))
        return NULL;
    PyObject *result = NULL;
    if (pos < 0 || pos > data.len) {
        PyErr_SetString(PyExc_ValueError, "pos out of range");
        goto out;
    }
    const unsigned char *buf = (const unsigned char *)data.buf;
    while (data.len - pos >= 32) {
        const unsigned char *b = buf + pos;
        uint32_t blocktype = get32(b, big), blocklen = get32(b + 4, big);
        if (blocktype != 6 || blocklen % 4 || blocklen < 32 || (Py_ssize_t)blocklen > data.len - pos) break;
        if (get32(b + blocklen - 4, big) != blocklen) break;
        uint32_t intid = get32(b + 8, big), tshigh = get32(b + 12, big), tslow = get32(b + 16, big);
        uint32_t caplen = get32(b + 20, big);
        if (caplen == 0 || caplen > PCAP_MAX_CAPLEN || 20 + caplen + ((4 - caplen % 4) % 4) != blocklen - 12) break;
        if ((Py_ssize_t)intid >= PyList_GET_SIZE(interfaces)) break;
        PyObject *iface = PyList_GET_ITEM(interfaces, intid);
        if (!PyTuple_Check(iface) || PyTuple_GET_SIZE(iface) != 2) break;
        unsigned long linktype = PyLong_AsUnsignedLong(PyTuple_GET_ITEM(iface, 0));
        if (linktype == (unsigned long)-1 && PyErr_Occurred()) goto out;
        PyObject *resol = PyTuple_GET_ITEM(iface, 1);
        uint64_t ts = ((uint64_t)tshigh << 32) | tslow;
        double t;
        int overflow = 0;
        long long r = PyLong_AsLongLongAndOverflow(resol, &overflow);
        if (r == -1 && PyErr_Occurred()) goto out;
        if (!overflow && r > 0 && r <= (1LL << 53) && ts <= (1ULL << 53)) {
            t = (double)ts / (double)r; /* exact operands: one correctly rounded division, as Python's */
        } else { /* Python's true division of the integers */
            PyObject *num = PyLong_FromUnsignedLongLong(ts);
            if (num == NULL) goto out;
            PyObject *q = PyNumber_TrueDivide(num, resol);
            Py_DECREF(num);
            if (q == NULL) goto out;
            t = PyFloat_AsDouble(q);
            Py_DECREF(q);
            if (t == -1.0 && PyErr_Occurred()) goto out;
        }
        if (append_packet(out, t, linktype, b + 28, (Py_ssize_t)caplen) < 0) goto out;
        pos += blocklen;
    }
    result = PyLong_FromSsize_t(pos);
out:
    PyBuffer_Release(&data);
    return result;
}

/* -- whole valid frames of a stream, for wire.streams ----------------------------------

   cut_frames(data, max_payload) -> (end, frames): from the start of ``data`` (a frame boundary),
   while it holds a whole frame with the sync bytes, a length within ``max_payload`` and the
   right CRC, one (offset, command, payload, certainly_json) tuple per frame; ``end`` is where
   it stopped (the first byte that does not start such a frame, or len(data)).  What
   `FrameDecoder` reports for those bytes is exactly these frames: it takes over from ``end``.

   cut_frames(data, max_payload, frame_cls, base, out, record) -> (end, count): the same frames
   made as objects and appended to the list ``out``: each ``frame_cls(command, payload, base +
   offset)`` (made as `fill` makes it: its three slots in that order), and, with ``record`` a tuple
   (record_cls, seq, t, conn, dir), wrapped as ``record_cls(seq + i, t, conn, dir, frame)``.  It
   stops before the first frame whose payload is not certainly JSON too (the caller's decoder
   judges that one), so that every object made is a checked frame; ``count`` is how many. */

static PyObject *fill_layout(PyTypeObject *tp);

static PyObject *cut_make(const unsigned char *buf, Py_ssize_t n, int max_payload, PyObject *frame_cls,
                          Py_ssize_t base, PyObject *out, PyObject *record) {
    if (!PyType_Check(frame_cls) || !PyList_Check(out)) {
        PyErr_SetString(PyExc_TypeError, "cut_frames: frame_cls must be a class and out a list");
        return NULL;
    }
    PyTypeObject *ftp = (PyTypeObject *)frame_cls, *rtp = NULL;
    PyObject *flayout = fill_layout(ftp), *rlayout = NULL, *rt = NULL, *rconn = NULL, *rdir = NULL;
    if (flayout == NULL) return NULL;
    if (PyBytes_GET_SIZE(flayout) != 3 * (Py_ssize_t)sizeof(Py_ssize_t)) {
        PyErr_Format(PyExc_TypeError, "cut_frames: %s does not have 3 slots", ftp->tp_name);
        return NULL;
    }
    Py_ssize_t seq = 0;
    if (record != Py_None) {
        if (!PyTuple_Check(record) || PyTuple_GET_SIZE(record) != 5 || !PyType_Check(PyTuple_GET_ITEM(record, 0))) {
            PyErr_SetString(PyExc_TypeError, "cut_frames: record must be (record_cls, seq, t, conn, dir)");
            return NULL;
        }
        rtp = (PyTypeObject *)PyTuple_GET_ITEM(record, 0);
        rlayout = fill_layout(rtp);
        if (rlayout == NULL) return NULL;
        if (PyBytes_GET_SIZE(rlayout) != 5 * (Py_ssize_t)sizeof(Py_ssize_t)) {
            PyErr_Format(PyExc_TypeError, "cut_frames: %s does not have 5 slots", rtp->tp_name);
            return NULL;
        }
        seq = PyLong_AsSsize_t(PyTuple_GET_ITEM(record, 1));
        if (seq == -1 && PyErr_Occurred()) return NULL;
        rt = PyTuple_GET_ITEM(record, 2);
        rconn = PyTuple_GET_ITEM(record, 3);
        rdir = PyTuple_GET_ITEM(record, 4);
    }
    const Py_ssize_t *fo = (const Py_ssize_t *)PyBytes_AS_STRING(flayout);
    const Py_ssize_t *ro = rlayout == NULL ? NULL : (const Py_ssize_t *)PyBytes_AS_STRING(rlayout);
    Py_ssize_t pos = 0, count = 0;
    while (n - pos >= OVERHEAD && buf[pos] == 0x4E && buf[pos + 1] == 0x66) {
        Py_ssize_t length = ((Py_ssize_t)buf[pos + 2] << 8) | buf[pos + 3];
        if (length > max_payload || n - pos < OVERHEAD + length) break;
        const unsigned char *body = buf + pos + 2, *payload = buf + pos + HEADER;
        if (crc32_update(0, body, (size_t)(4 + length)) != be32(payload + length)) break;
        if (length != 0 && !json_valid_bytes(payload, payload + length)) break;
        unsigned command = ((unsigned)buf[pos + 4] << 8) | buf[pos + 5];
        PyObject *cmd = PyLong_FromUnsignedLong(command);
        PyObject *data = PyBytes_FromStringAndSize((const char *)payload, length);
        PyObject *offset = PyLong_FromSsize_t(base + pos);
        PyObject *frame = cmd == NULL || data == NULL || offset == NULL ? NULL : ftp->tp_alloc(ftp, 0);
        if (frame == NULL) {
            Py_XDECREF(cmd);
            Py_XDECREF(data);
            Py_XDECREF(offset);
            return NULL;
        }
        *(PyObject **)((char *)frame + fo[0]) = cmd; /* the references made above, given to the frame */
        *(PyObject **)((char *)frame + fo[1]) = data;
        *(PyObject **)((char *)frame + fo[2]) = offset;
        PyObject *item = frame;
        if (rtp != NULL) {
            PyObject *number = PyLong_FromSsize_t(seq + count);
            item = number == NULL ? NULL : rtp->tp_alloc(rtp, 0);
            if (item == NULL) {
                Py_XDECREF(number);
                Py_DECREF(frame);
                return NULL;
            }
            *(PyObject **)((char *)item + ro[0]) = number;
            *(PyObject **)((char *)item + ro[1]) = Py_NewRef(rt);
            *(PyObject **)((char *)item + ro[2]) = Py_NewRef(rconn);
            *(PyObject **)((char *)item + ro[3]) = Py_NewRef(rdir);
            *(PyObject **)((char *)item + ro[4]) = frame;
        }
        int rc = PyList_Append(out, item);
        Py_DECREF(item);
        if (rc < 0) return NULL;
        count++;
        pos += OVERHEAD + length;
    }
    return Py_BuildValue("(nn)", pos, count);
}

static PyObject *cut_frames(PyObject *self, PyObject *args) {
    Py_buffer data;
    int max_payload;
    PyObject *frame_cls = NULL, *out = NULL, *record = Py_None;
    Py_ssize_t base = 0;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*i|OnOO", &data, &max_payload, &frame_cls, &base, &out, &record)) return NULL;
    const unsigned char *buf = (const unsigned char *)data.buf;
    Py_ssize_t n = data.len, pos = 0;
    PyObject *frames = NULL, *result = NULL;
    if (frame_cls != NULL) {
        if (out == NULL) {
            PyErr_SetString(PyExc_TypeError, "cut_frames: frame_cls given without base and out");
        } else {
            result = cut_make(buf, n, max_payload, frame_cls, base, out, record);
        }
        goto out;
    }
    frames = PyList_New(0);
    if (frames == NULL) goto out;
    while (n - pos >= OVERHEAD && buf[pos] == 0x4E && buf[pos + 1] == 0x66) {
        Py_ssize_t length = ((Py_ssize_t)buf[pos + 2] << 8) | buf[pos + 3];
        if (length > max_payload || n - pos < OVERHEAD + length) break;
        const unsigned char *body = buf + pos + 2, *payload = buf + pos + HEADER;
        uint32_t crc = be32(payload + length);
        if (crc32_update(0, body, (size_t)(4 + length)) != crc) break;
        unsigned command = ((unsigned)buf[pos + 4] << 8) | buf[pos + 5];
        int certain = length == 0 || json_valid_bytes(payload, payload + length);
        PyObject *item = Py_BuildValue("(nIy#N)", pos, command, (const char *)payload, length, PyBool_FromLong(certain));
        if (item == NULL) goto out;
        int rc = PyList_Append(frames, item);
        Py_DECREF(item);
        if (rc < 0) goto out;
        pos += OVERHEAD + length;
    }
    result = Py_BuildValue("(nO)", pos, frames);
out:
    Py_XDECREF(frames);
    PyBuffer_Release(&data);
    return result;
}

/* -- decode --format jsonl: the row of a frame ------------------------------------------

   frame_row(t, conn, dir, head, payload, seq) -> str | None: the ``decode --format jsonl``
   line of a frame whose payload is JSON, what `trace.records.record_json` and `wire.frame.json_text`
   write for it: {"t":T,"conn":C,"dir":"D"<head>,"payload":P,"error":null,"seq":S}, where ``head``
   is the command's ',"command":"0x....","name":...' and P the payload as Python's json module
   writes what it parsed (compact; a float as repr() writes it, an integer as int() reads it,
   Infinity for what overflows a double).  None when the payload is not certainly JSON
   (json_valid) or is one this writer leaves to Python: a string with an escape, an object with
   a repeated key or more than ROW_KEYS keys (or more than ROW_KEY_STACK in the objects open at once). */

#if defined(__GNUC__)
#define NOINLINE __attribute__((noinline))
#else
#define NOINLINE
#endif
#define ROW_KEYS 64        /* keys of one object */
#define ROW_KEY_STACK 512  /* keys of the objects open at once (they share one stack: no key array per
                              nesting level on the C stack, whatever a thread's stack size) */

typedef struct {
    const unsigned char *at[ROW_KEY_STACK];
    Py_ssize_t len[ROW_KEY_STACK];
    int top;
} Keys;

typedef struct {
    char *p;
    Py_ssize_t n, cap;
    char small[512];
} Out;

static int out_put(Out *o, const void *s, Py_ssize_t n) {
    if (o->n + n > o->cap) {
        Py_ssize_t cap = o->cap * 2;
        while (cap < o->n + n) cap *= 2;
        char *p = o->p == o->small ? PyMem_Malloc((size_t)cap) : PyMem_Realloc(o->p, (size_t)cap);
        if (p == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        if (o->p == o->small) memcpy(p, o->small, (size_t)o->n);
        o->p = p;
        o->cap = cap;
    }
    memcpy(o->p + o->n, s, (size_t)n);
    o->n += n;
    return 0;
}

static int out_double(Out *o, double d) {
    if (Py_IS_INFINITY(d)) return d > 0 ? out_put(o, "Infinity", 8) : out_put(o, "-Infinity", 9);
    char *text = PyOS_double_to_string(d, 'r', 0, Py_DTSF_ADD_DOT_0, NULL);
    if (text == NULL) return -1;
    int rc = out_put(o, text, (Py_ssize_t)strlen(text));
    PyMem_Free(text);
    return rc;
}

/* A JSON number with a fraction and no exponent that is already what repr() writes for its double:
   at most 15 significant digits (DBL_DIG: such a decimal comes back from its double, and no other
   decimal of that many digits or fewer has that double, so it is the shortest, which repr() writes),
   no trailing zero but in "N.0", and a point repr() writes without an exponent (at most three zeros
   after "0.").  Anything else is converted (float(), then repr()). */
static int float_is_repr(const unsigned char *s, Py_ssize_t n) {
    const unsigned char *e = s + n;
    if (s < e && *s == '-') s++;
    const unsigned char *dot = memchr(s, '.', (size_t)(e - s));
    if (dot == NULL || memchr(s, 'e', (size_t)(e - s)) != NULL || memchr(s, 'E', (size_t)(e - s)) != NULL)
        return 0;
    Py_ssize_t ints = dot - s, fracs = e - dot - 1;
    if (fracs < 1 || (fracs > 1 && e[-1] == '0')) return 0;
    Py_ssize_t sig;
    if (ints == 1 && s[0] == '0') {
        const unsigned char *f = dot + 1;
        while (f < e && *f == '0') f++;
        if (f == e) return 1; /* 0.0 (and -0.0) */
        if (f - dot - 1 > 3) return 0; /* repr() writes 1e-05 and smaller with an exponent */
        sig = e - f;
    } else {
        sig = ints + fracs;
    }
    return sig <= 15;
}

/* a number at s (valid JSON), written as Python writes what it parses (its own frame: the recursion
   of row_value stays small) */
static NOINLINE const unsigned char *row_number(const unsigned char *s, const unsigned char *e, Out *o, int *err) {
    const unsigned char *end = json_number(s, e);
    if (end == NULL) return NULL;
    Py_ssize_t n = end - s;
    if (memchr(s, '.', (size_t)n) == NULL && memchr(s, 'e', (size_t)n) == NULL &&
        memchr(s, 'E', (size_t)n) == NULL) {
        /* an integer: int() of its digits, -0 being 0 */
        if (n == 2 && s[0] == '-' && s[1] == '0') return out_put(o, "0", 1) < 0 ? (*err = 1, NULL) : end;
        return out_put(o, s, n) < 0 ? (*err = 1, NULL) : end;
    }
    if (float_is_repr(s, n)) return out_put(o, s, n) < 0 ? (*err = 1, NULL) : end;
    char small[64];
    char *text = n < (Py_ssize_t)sizeof small ? small : PyMem_Malloc((size_t)n + 1);
    if (text == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    memcpy(text, s, (size_t)n);
    text[n] = 0;
    double d = PyOS_string_to_double(text, NULL, NULL); /* float(): overflow is +-inf */
    if (text != small) PyMem_Free(text);
    if (d == -1.0 && PyErr_Occurred()) goto fail;
    return out_double(o, d) < 0 ? (*err = 1, NULL) : end;
fail:
    *err = 1;
    return NULL;
}

/* the value at s (valid JSON: json_valid said so), written as Python writes what it parses; returns
   the byte after it, NULL to leave the payload to Python (``*err`` set when a Python error is set) */
static const unsigned char *row_value(const unsigned char *s, const unsigned char *e, Out *o, Keys *k, int depth,
                                      int *err) {
    s = skip_ws(s, e);
    if (s >= e || depth > MAX_DEPTH) return NULL;
    unsigned char c = *s;
    if (c == '"') {
        const unsigned char *end = json_string(s + 1, e);
        if (end == NULL || memchr(s, '\\', (size_t)(end - s)) != NULL) return NULL;
        if (out_put(o, s, end - s) < 0) goto fail;
        return end;
    }
    if (c == '{' || c == '[') {
        int first = k->top, object = c == '{';
        unsigned char close = object ? '}' : ']';
        if (out_put(o, s, 1) < 0) goto fail;
        s = skip_ws(s + 1, e);
        if (s < e && *s == close) return out_put(o, s, 1) < 0 ? (*err = 1, NULL) : s + 1;
        for (;;) {
            if (object) {
                s = skip_ws(s, e);
                if (s >= e || *s != '"' || k->top - first == ROW_KEYS || k->top == ROW_KEY_STACK) return NULL;
                const unsigned char *end = json_string(s + 1, e);
                if (end == NULL || memchr(s, '\\', (size_t)(end - s)) != NULL) return NULL;
                for (int i = first; i < k->top; i++)
                    if (k->len[i] == end - s && memcmp(k->at[i], s, (size_t)(end - s)) == 0) return NULL; /* repeated */
                k->at[k->top] = s;
                k->len[k->top++] = end - s;
                if (out_put(o, s, end - s) < 0 || out_put(o, ":", 1) < 0) goto fail;
                s = skip_ws(end, e);
                if (s >= e || *s != ':') return NULL;
                s++;
            }
            s = row_value(s, e, o, k, depth + 1, err);
            if (s == NULL) return NULL;
            s = skip_ws(s, e);
            if (s >= e) return NULL;
            if (*s == close) {
                k->top = first; /* this object's keys are done with */
                return out_put(o, s, 1) < 0 ? (*err = 1, NULL) : s + 1;
            }
            if (*s != ',' || out_put(o, ",", 1) < 0) {
                if (*s == ',') goto fail;
                return NULL;
            }
            s++;
        }
    }
    if (c == '-' || IS_DIGIT(c)) return row_number(s, e, o, err);
    const unsigned char *end = c == 't' ? literal(s, e, "true", 4)
                               : c == 'f' ? literal(s, e, "false", 5)
                               : c == 'n' ? literal(s, e, "null", 4)
                                          : NULL;
    if (end == NULL) return NULL;
    return out_put(o, s, end - s) < 0 ? (*err = 1, NULL) : end;
fail:
    *err = 1;
    return NULL;
}

static int out_int(Out *o, long long v) {
    char text[32];
    int n = snprintf(text, sizeof text, "%lld", v);
    return out_put(o, text, n);
}

/* One frame's row appended to ``o`` (no newline): 1 written, 0 when the payload is one this writer leaves
   to Python (``o`` as it was), -1 on an error (set). */
static int put_row(Out *o, double t, long long conn, const char *dir, Py_ssize_t dir_n, const char *head,
                   Py_ssize_t head_n, const unsigned char *s, Py_ssize_t len, long long seq) {
    Py_ssize_t start = o->n;
    const unsigned char *e = s + len;
    int err = 0;
    if (out_put(o, "{\"t\":", 5) < 0 || out_double(o, t) < 0 || out_put(o, ",\"conn\":", 8) < 0 ||
        out_int(o, conn) < 0 || out_put(o, ",\"dir\":\"", 8) < 0 || out_put(o, dir, dir_n) < 0 ||
        out_put(o, "\"", 1) < 0 || out_put(o, head, head_n) < 0 || out_put(o, ",\"payload\":", 11) < 0)
        return -1;
    if (len == 0) {
        if (out_put(o, "null", 4) < 0) return -1;
    } else {
        if (!json_valid_bytes(s, e)) {
            o->n = start;
            return 0;
        }
        Keys keys;
        keys.top = 0;
        const unsigned char *end = row_value(s, e, o, &keys, 0, &err);
        if (err) return -1;
        if (end == NULL || skip_ws(end, e) != e) {
            o->n = start;
            return 0;
        }
    }
    if (out_put(o, ",\"error\":null,\"seq\":", 20) < 0 || out_int(o, seq) < 0 || out_put(o, "}", 1) < 0) return -1;
    return 1;
}

static PyObject *frame_row(PyObject *self, PyObject *args) {
    double t;
    long long conn, seq;
    const char *dir, *head;
    Py_ssize_t dir_n, head_n;
    Py_buffer payload;
    (void)self;
    if (!PyArg_ParseTuple(args, "dLs#s#y*L", &t, &conn, &dir, &dir_n, &head, &head_n, &payload, &seq)) return NULL;
    if (Py_IS_NAN(t)) { /* Python writes NaN */
        PyBuffer_Release(&payload);
        Py_RETURN_NONE;
    }
    Out o;
    o.p = o.small;
    o.n = 0;
    o.cap = (Py_ssize_t)sizeof o.small;
    PyObject *result = NULL;
    int rc = put_row(&o, t, conn, dir, dir_n, head, head_n, (const unsigned char *)payload.buf, payload.len, seq);
    if (rc == 0)
        result = Py_NewRef(Py_None);
    else if (rc > 0)
        result = PyUnicode_DecodeUTF8(o.p, o.n, NULL);
    if (o.p != o.small) PyMem_Free(o.p);
    PyBuffer_Release(&payload);
    return result;
}

/* frame_rows(records, start, record_cls, frame_cls, dirs, heads) -> (end, text): the rows of
   records[start:end], each ended by a newline, as frame_row writes them; it stops at the first record
   it does not write: not exactly a ``record_cls`` holding exactly a ``frame_cls`` (their slots in the
   orders seq, t, conn, dir, item and command, payload, offset), a time not a float, a number not an
   int within 64 bits, a direction not one of ``dirs`` ((direction, text) pairs, by identity), a command
   word without its head in the dict ``heads``, or a payload frame_row leaves to Python. */
static PyObject *frame_rows(PyObject *self, PyObject *args) {
    PyObject *records, *record_cls, *frame_cls, *dirs, *heads;
    Py_ssize_t i;
    (void)self;
    if (!PyArg_ParseTuple(args, "O!nO!O!O!O!", &PyList_Type, &records, &i, &PyType_Type, &record_cls, &PyType_Type,
                          &frame_cls, &PyTuple_Type, &dirs, &PyDict_Type, &heads))
        return NULL;
    PyObject *rlayout = fill_layout((PyTypeObject *)record_cls);
    if (rlayout == NULL) return NULL;
    PyObject *flayout = fill_layout((PyTypeObject *)frame_cls);
    if (flayout == NULL) return NULL;
    if (PyBytes_GET_SIZE(rlayout) != 5 * (Py_ssize_t)sizeof(Py_ssize_t) ||
        PyBytes_GET_SIZE(flayout) != 3 * (Py_ssize_t)sizeof(Py_ssize_t)) {
        PyErr_SetString(PyExc_TypeError, "frame_rows: a record of 5 slots holding a frame of 3 expected");
        return NULL;
    }
    Py_ssize_t ndirs = PyTuple_GET_SIZE(dirs);
    for (Py_ssize_t d = 0; d < ndirs; d++) {
        PyObject *pair = PyTuple_GET_ITEM(dirs, d);
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2 || !PyUnicode_Check(PyTuple_GET_ITEM(pair, 1))) {
            PyErr_SetString(PyExc_TypeError, "frame_rows: dirs must hold (direction, text) pairs");
            return NULL;
        }
    }
    const Py_ssize_t *ro = (const Py_ssize_t *)PyBytes_AS_STRING(rlayout);
    const Py_ssize_t *fo = (const Py_ssize_t *)PyBytes_AS_STRING(flayout);
    if (i < 0) i = 0;
    Out o;
    o.p = o.small;
    o.n = 0;
    o.cap = (Py_ssize_t)sizeof o.small;
    PyObject *result = NULL;
    for (; i < PyList_GET_SIZE(records); i++) {
        PyObject *rec = PyList_GET_ITEM(records, i);
        if ((PyObject *)Py_TYPE(rec) != record_cls) break;
        PyObject *seq_o = *(PyObject **)((char *)rec + ro[0]), *t_o = *(PyObject **)((char *)rec + ro[1]);
        PyObject *conn_o = *(PyObject **)((char *)rec + ro[2]), *dir_o = *(PyObject **)((char *)rec + ro[3]);
        PyObject *item = *(PyObject **)((char *)rec + ro[4]);
        if (item == NULL || seq_o == NULL || t_o == NULL || conn_o == NULL || dir_o == NULL) break;
        if ((PyObject *)Py_TYPE(item) != frame_cls || !PyFloat_CheckExact(t_o) || !PyLong_CheckExact(seq_o) ||
            !PyLong_CheckExact(conn_o))
            break;
        PyObject *dir_text = NULL;
        for (Py_ssize_t d = 0; d < ndirs; d++) {
            PyObject *pair = PyTuple_GET_ITEM(dirs, d);
            if (PyTuple_GET_ITEM(pair, 0) == dir_o) dir_text = PyTuple_GET_ITEM(pair, 1);
        }
        PyObject *command = *(PyObject **)((char *)item + fo[0]), *payload = *(PyObject **)((char *)item + fo[1]);
        if (dir_text == NULL || command == NULL || payload == NULL || !PyBytes_CheckExact(payload) ||
            !PyLong_CheckExact(command) || Py_IS_NAN(PyFloat_AS_DOUBLE(t_o)))
            break;
        PyObject *head = PyDict_GetItemWithError(heads, command);
        if (head == NULL) {
            if (PyErr_Occurred()) goto out;
            break;
        }
        if (!PyUnicode_Check(head)) break;
        int overflow = 0;
        long long seq = PyLong_AsLongLongAndOverflow(seq_o, &overflow), conn = 0;
        if (!overflow) conn = PyLong_AsLongLongAndOverflow(conn_o, &overflow);
        if (overflow) break;
        Py_ssize_t dir_n, head_n;
        const char *dir = PyUnicode_AsUTF8AndSize(dir_text, &dir_n), *head_s = PyUnicode_AsUTF8AndSize(head, &head_n);
        if (dir == NULL || head_s == NULL) goto out;
        int rc = put_row(&o, PyFloat_AS_DOUBLE(t_o), conn, dir, dir_n, head_s, head_n,
                         (const unsigned char *)PyBytes_AS_STRING(payload), PyBytes_GET_SIZE(payload), seq);
        if (rc < 0) goto out;
        if (rc == 0) break;
        if (out_put(&o, "\n", 1) < 0) goto out;
    }
    {
        PyObject *text = PyUnicode_DecodeUTF8(o.p, o.n, NULL);
        if (text != NULL) {
            result = Py_BuildValue("(nN)", i, text);
        }
    }
out:
    if (o.p != o.small) PyMem_Free(o.p);
    return result;
}

/* -- fill: an instance of a slotted class from its slot values ------------------------------- */

/* id(type) -> (type, bytes): the Py_ssize_t offsets of its slots in __slots__ order.  Keyed by identity (a
 * metaclass's __eq__ must not make two classes share a layout); the entry holds the type, so its address
 * stays its own. */
static PyObject *fill_layouts = NULL;

static PyObject *fill_refuse(PyTypeObject *tp, const char *why) {
    PyErr_Format(PyExc_TypeError, "fill: %s %s", tp->tp_name, why);
    return NULL;
}

/* The offsets of the object slots __slots__ names, in its order, checked to be exactly the instance's
 * storage: each a member descriptor of this class, a writable object slot, inside the instance, none
 * twice.  Anything else (static types, bases, __dict__, __weakref__, other descriptors) is refused. */
static PyObject *fill_new_layout(PyTypeObject *tp) {
    if (!(tp->tp_flags & Py_TPFLAGS_HEAPTYPE) || tp->tp_dict == NULL || tp->tp_base != &PyBaseObject_Type ||
        tp->tp_dictoffset != 0 || tp->tp_weaklistoffset != 0 || tp->tp_itemsize != 0 || tp->tp_alloc == NULL)
        return fill_refuse(tp, "is not a class of object slots only");
    PyObject *slots = PyDict_GetItemString(tp->tp_dict, "__slots__");
    if (slots == NULL || !PyTuple_Check(slots)) return fill_refuse(tp, "is not a class of object slots only");
    Py_ssize_t n = PyTuple_GET_SIZE(slots);
    if ((size_t)tp->tp_basicsize != sizeof(PyObject) + (size_t)n * sizeof(PyObject *))
        return fill_refuse(tp, "holds more than its __slots__");
    PyObject *layout = PyBytes_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(Py_ssize_t));
    if (layout == NULL) return NULL;
    Py_ssize_t *offsets = (Py_ssize_t *)PyBytes_AS_STRING(layout);
    unsigned char *taken = PyMem_Calloc((size_t)n + 1, 1);
    if (taken == NULL) {
        Py_DECREF(layout);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *name = PyTuple_GET_ITEM(slots, i);
        PyObject *descr = PyUnicode_Check(name) ? PyDict_GetItemWithError(tp->tp_dict, name) : NULL;
        PyMemberDef *member = NULL;
        if (descr != NULL && Py_IS_TYPE(descr, &PyMemberDescr_Type) && PyDescr_TYPE(descr) == tp)
            member = ((PyMemberDescrObject *)descr)->d_member;
        Py_ssize_t off = member == NULL ? -1 : member->offset;
        Py_ssize_t index = (off - (Py_ssize_t)sizeof(PyObject)) / (Py_ssize_t)sizeof(PyObject *);
        if (member == NULL || member->type != T_OBJECT_EX || (member->flags & READONLY) ||
            off < (Py_ssize_t)sizeof(PyObject) || (off - (Py_ssize_t)sizeof(PyObject)) % (Py_ssize_t)sizeof(PyObject *) ||
            index >= n || taken[index]) {
            PyMem_Free(taken);
            Py_DECREF(layout);
            if (PyErr_Occurred()) return NULL;
            PyErr_Format(PyExc_TypeError, "fill: slot %zd of %s is not one of its own object slots", i, tp->tp_name);
            return NULL;
        }
        taken[index] = 1;
        offsets[i] = off;
    }
    PyMem_Free(taken);
    return layout;
}

static PyObject *fill_layout(PyTypeObject *tp) {
    PyObject *key = PyLong_FromVoidPtr(tp);
    if (key == NULL) return NULL;
    PyObject *found = PyDict_GetItemWithError(fill_layouts, key);
    if (found != NULL) {
        Py_DECREF(key);
        return PyTuple_GET_ITEM(found, 1); /* borrowed: the cache keeps it */
    }
    PyObject *layout = PyErr_Occurred() ? NULL : fill_new_layout(tp);
    PyObject *entry = layout == NULL ? NULL : PyTuple_Pack(2, (PyObject *)tp, layout);
    Py_XDECREF(layout);
    int failed = entry == NULL || PyDict_SetItem(fill_layouts, key, entry) < 0;
    Py_DECREF(key);
    Py_XDECREF(entry); /* the cache holds it */
    return failed ? NULL : PyTuple_GET_ITEM(entry, 1);
}

static PyObject *fill(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs < 1 || !PyType_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "fill(cls, *values): cls must be a class");
        return NULL;
    }
    PyTypeObject *tp = (PyTypeObject *)args[0];
    PyObject *layout = fill_layout(tp);
    if (layout == NULL) return NULL;
    Py_ssize_t n = PyBytes_GET_SIZE(layout) / (Py_ssize_t)sizeof(Py_ssize_t);
    if (nargs - 1 != n) {
        PyErr_Format(PyExc_TypeError, "fill: %s has %zd slots, got %zd values", tp->tp_name, n, nargs - 1);
        return NULL;
    }
    const Py_ssize_t *offsets = (const Py_ssize_t *)PyBytes_AS_STRING(layout);
    PyObject *obj = tp->tp_alloc(tp, 0);
    if (obj == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) *(PyObject **)((char *)obj + offsets[i]) = Py_NewRef(args[i + 1]);
    return obj;
}

/* -- check: the rule engine's lane for contents judged before --------------------------------

   engine_lane(records, start, view) -> end: what `check.engine.RuleEngine.feed` does for each of
   records[start:end], a run of frames whose contents the engine has judged before and which settle
   nothing new: the engine hands in its state (``view``, built by `RuleEngine._lane_view`) and takes
   back the records from ``end`` on, the first one this lane does not do whole.  It does a record
   only when every condition below holds, checked before anything is changed:

   - exactly a Record holding exactly a Frame, a float time, a direction C2S or S2C;
   - no reply deadline of a request still waiting passes at its time (`Session.advance` would return
     nothing; the deadlines of requests answered already that pass are dropped, as it drops them);
   - the message reader holds its content (command, payload), the engine its plan for (direction,
     command), a plan whose every rule is pure with an outcome remembered for (direction, command,
     payload), or a plan of no rules; the coverage counts of the command exist;
   - a request: its spec's replies do not depend on its payload, and its connection is known to the
     pairing; a reply: its connection has exactly one request waiting, of a command it answers,
     nothing expired, forgotten or in doubt, the request a Frame without error, and the pair's plan
     pure with an outcome remembered for (request command, payload, reply command, payload, False)
     (or a plan of no rules).

   Then, as the Python path: the stream's last frame time, the outcomes' repeats, the time, the
   counts ("sent", "seen", "answered"); a request that expects a reply becomes a Pending (its slots:
   deadline, doubt, expects, gap, optional, request, resolved) of a Message (record, command, and
   the reader's content) on its connection and in the deadlines; an answered request is resolved
   (`Session.received`'s lone fast path).  Nothing found, so nothing returned but where it stopped;
   the times reach the engine through view[0] (a list: [now]). */

static PyObject *s_handlers, *s_pure, *s_every, *s_repeats, *s_kind, *s_replies_by, *s_replies, *s_forgotten,
    *s_pending, *s_expired, *s_doubts, *s_expects, *s_request, *s_record, *s_error, *s_command, *s_gap_seq,
    *s_answered, *s_resolved, *s_deadline, *s_seq, *s_t, *s_sent, *s_seen, *s_request_kind, *s_append,
    *s_discard, *s_popleft;

static PyObject *lane_one = NULL;

static PyObject *one_int(void) { return lane_one; }

static int lane_ready = 0;

static int lane_names(void) {
    if (lane_ready) return 0;
#define NAME(var, text)                                  \
    if ((var = PyUnicode_InternFromString(text)) == NULL) \
        return -1;
    NAME(s_handlers, "handlers") NAME(s_pure, "pure") NAME(s_every, "every") NAME(s_repeats, "repeats")
    NAME(s_kind, "kind") NAME(s_replies_by, "replies_by") NAME(s_replies, "replies") NAME(s_forgotten, "forgotten")
    NAME(s_pending, "pending") NAME(s_expired, "expired") NAME(s_doubts, "doubts") NAME(s_expects, "expects")
    NAME(s_request, "request") NAME(s_record, "record") NAME(s_error, "error") NAME(s_command, "command")
    NAME(s_gap_seq, "gap_seq") NAME(s_answered, "answered") NAME(s_resolved, "resolved") NAME(s_deadline, "deadline")
    NAME(s_seq, "seq") NAME(s_t, "t") NAME(s_sent, "sent") NAME(s_seen, "seen") NAME(s_request_kind, "request")
    NAME(s_append, "append") NAME(s_discard, "discard") NAME(s_popleft, "popleft")
#undef NAME
    if (lane_one == NULL && (lane_one = PyLong_FromLong(1)) == NULL) return -1;
    lane_ready = 1; /* only once every name is made (a failure part way makes them again next time) */
    return 0;
}

/* len(obj) == 0 for a sized object, -1 on an error */
static int lane_empty(PyObject *obj) {
    Py_ssize_t n = PyObject_Length(obj);
    return n < 0 ? -1 : n == 0;
}

/* A plan's state: 1 no rules, 2 pure rules only, 0 rules that must be called, -1 an error */
static int lane_plan(PyObject *plan) {
    PyObject *handlers = PyObject_GetAttr(plan, s_handlers);
    if (handlers == NULL) return -1;
    int none = lane_empty(handlers);
    Py_DECREF(handlers);
    if (none != 0) return none; /* 1 or -1 */
    PyObject *every = PyObject_GetAttr(plan, s_every);
    if (every == NULL) return -1;
    int no_every = lane_empty(every);
    Py_DECREF(every);
    if (no_every < 0) return -1;
    return no_every ? 2 : 0;
}

/* obj.name += 1 for an int attribute, -1 on an error */
static int lane_incr_attr(PyObject *obj, PyObject *name) {
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL) return -1;
    PyObject *w = PyNumber_Add(v, one_int());
    Py_DECREF(v);
    if (w == NULL) return -1;
    int rc = PyObject_SetAttr(obj, name, w);
    Py_DECREF(w);
    return rc;
}

/* counts[key] += 1 (counts.get(key, 0) + 1), -1 on an error */
static int lane_incr_item(PyObject *counts, PyObject *key) {
    PyObject *v = PyDict_GetItemWithError(counts, key);
    if (v == NULL && PyErr_Occurred()) return -1;
    PyObject *w = v == NULL ? PyLong_FromLong(1) : PyNumber_Add(v, one_int());
    if (w == NULL) return -1;
    int rc = PyDict_SetItem(counts, key, w);
    Py_DECREF(w);
    return rc;
}

#define LANE_MAX_HELD 24

typedef struct {
    PyObject *held[LANE_MAX_HELD];
    int n;
} Held;

static PyObject *hold(Held *h, PyObject *obj) { /* keeps a new reference until the record is done */
    if (obj != NULL) {
        if (h->n >= LANE_MAX_HELD) { /* a path holding more than it was counted for: an error, not an overflow */
            Py_DECREF(obj);
            PyErr_SetString(PyExc_SystemError, "engine_lane: more references held than counted for");
            return NULL;
        }
        h->held[h->n++] = obj;
    }
    return obj;
}

static void release(Held *h) {
    while (h->n > 0) Py_DECREF(h->held[--h->n]);
}

static PyObject *engine_lane(PyObject *self, PyObject *args) {
    PyObject *records, *view;
    Py_ssize_t i;
    (void)self;
    if (!PyArg_ParseTuple(args, "O!nO!", &PyList_Type, &records, &i, &PyTuple_Type, &view)) return NULL;
    if (lane_names() < 0) return NULL;
    if (PyTuple_GET_SIZE(view) != 18) {
        PyErr_SetString(PyExc_TypeError, "engine_lane: a view of 18 parts expected");
        return NULL;
    }
    PyObject *nowbox = PyTuple_GET_ITEM(view, 0), *read = PyTuple_GET_ITEM(view, 1),
             *plans = PyTuple_GET_ITEM(view, 2), *pair_plans = PyTuple_GET_ITEM(view, 3),
             *outcomes = PyTuple_GET_ITEM(view, 4), *sent = PyTuple_GET_ITEM(view, 5),
             *seen = PyTuple_GET_ITEM(view, 6), *last = PyTuple_GET_ITEM(view, 7), *gaps = PyTuple_GET_ITEM(view, 8),
             *conns = PyTuple_GET_ITEM(view, 9), *deadlines = PyTuple_GET_ITEM(view, 10),
             *timeout_o = PyTuple_GET_ITEM(view, 11), *c2s = PyTuple_GET_ITEM(view, 12),
             *s2c = PyTuple_GET_ITEM(view, 13), *record_cls = PyTuple_GET_ITEM(view, 14),
             *frame_cls = PyTuple_GET_ITEM(view, 15), *message_cls = PyTuple_GET_ITEM(view, 16),
             *pending_cls = PyTuple_GET_ITEM(view, 17);
    if (!PyList_Check(nowbox) || PyList_GET_SIZE(nowbox) != 1 || !PyDict_Check(read) || !PyDict_Check(plans) ||
        !PyDict_Check(pair_plans) || !PyDict_Check(outcomes) || !PyDict_Check(sent) || !PyDict_Check(seen) ||
        !PyDict_Check(last) || !PyAnySet_Check(gaps) || !PyDict_Check(conns) || !PyType_Check(record_cls) ||
        !PyType_Check(frame_cls) || !PyType_Check(message_cls) || !PyType_Check(pending_cls) ||
        !PyFloat_Check(timeout_o)) {
        PyErr_SetString(PyExc_TypeError, "engine_lane: a view of the engine's state expected");
        return NULL;
    }
    PyObject *rl = fill_layout((PyTypeObject *)record_cls), *fl = fill_layout((PyTypeObject *)frame_cls);
    if (rl == NULL || fl == NULL) return NULL;
    PyObject *ml = fill_layout((PyTypeObject *)message_cls), *pl = fill_layout((PyTypeObject *)pending_cls);
    if (ml == NULL || pl == NULL) return NULL;
    if (PyBytes_GET_SIZE(rl) != 5 * (Py_ssize_t)sizeof(Py_ssize_t) ||
        PyBytes_GET_SIZE(fl) != 3 * (Py_ssize_t)sizeof(Py_ssize_t) ||
        PyBytes_GET_SIZE(ml) != 7 * (Py_ssize_t)sizeof(Py_ssize_t) ||
        PyBytes_GET_SIZE(pl) != 7 * (Py_ssize_t)sizeof(Py_ssize_t)) {
        PyErr_SetString(PyExc_TypeError, "engine_lane: records, frames, messages and pendings of 5, 3, 7 and 7 slots");
        return NULL;
    }
    const Py_ssize_t *ro = (const Py_ssize_t *)PyBytes_AS_STRING(rl), *fo = (const Py_ssize_t *)PyBytes_AS_STRING(fl);
    const Py_ssize_t *mo = (const Py_ssize_t *)PyBytes_AS_STRING(ml), *po = (const Py_ssize_t *)PyBytes_AS_STRING(pl);
    double timeout = PyFloat_AS_DOUBLE(timeout_o);
    PyObject *now_o = PyList_GET_ITEM(nowbox, 0);
    double now = PyFloat_AsDouble(now_o);
    if (now == -1.0 && PyErr_Occurred()) return NULL;
    Held h;
    h.n = 0;
    if (i < 0) i = 0;
    for (; i < PyList_GET_SIZE(records); i++) {
        release(&h);
        PyObject *rec = PyList_GET_ITEM(records, i);
        if ((PyObject *)Py_TYPE(rec) != record_cls) break;
        PyObject *t_o = *(PyObject **)((char *)rec + ro[1]), *conn = *(PyObject **)((char *)rec + ro[2]);
        PyObject *d = *(PyObject **)((char *)rec + ro[3]), *item = *(PyObject **)((char *)rec + ro[4]);
        if (t_o == NULL || conn == NULL || d == NULL || item == NULL || (PyObject *)Py_TYPE(item) != frame_cls ||
            !PyFloat_CheckExact(t_o) || (d != c2s && d != s2c))
            break;
        double t = PyFloat_AS_DOUBLE(t_o);
        PyObject *command = *(PyObject **)((char *)item + fo[0]), *payload = *(PyObject **)((char *)item + fo[1]);
        if (command == NULL || payload == NULL) break;
        /* the deadlines due at this time: those of requests answered already are dropped, as
           `Session.advance` drops them; one still waiting times out: the Python path */
        int due_waiting = 0;
        while (t > now) {
            Py_ssize_t waiting_n = PyObject_Length(deadlines);
            if (waiting_n < 0) goto error;
            if (waiting_n == 0) break;
            PyObject *first = PySequence_GetItem(deadlines, 0);
            if (first == NULL) goto error;
            PyObject *dl = PyObject_GetAttr(first, s_deadline);
            PyObject *resolved = dl == NULL ? NULL : PyObject_GetAttr(first, s_resolved);
            Py_DECREF(first);
            if (dl == NULL || resolved == NULL) {
                Py_XDECREF(dl);
                goto error;
            }
            double due = PyFloat_AsDouble(dl);
            Py_DECREF(dl);
            int done = PyObject_IsTrue(resolved);
            Py_DECREF(resolved);
            if ((due == -1.0 && PyErr_Occurred()) || done < 0) goto error;
            if (!(due < t)) break;
            if (!done) {
                due_waiting = 1;
                break;
            }
            PyObject *gone = PyObject_CallMethodNoArgs(deadlines, s_popleft);
            if (gone == NULL) goto error;
            Py_DECREF(gone);
        }
        if (due_waiting) break;
        PyObject *rkey = hold(&h, PyTuple_Pack(2, command, payload));
        if (rkey == NULL) goto error;
        PyObject *content = PyDict_GetItemWithError(read, rkey); /* (spec, payload, issues, None, deviations) */
        if (content == NULL) {
            if (PyErr_Occurred()) goto error;
            break;
        }
        if (!PyTuple_Check(content) || PyTuple_GET_SIZE(content) != 5) break;
        PyObject *pkey = hold(&h, PyTuple_Pack(2, d, command));
        if (pkey == NULL) goto error;
        PyObject *plan = PyDict_GetItemWithError(plans, pkey);
        if (plan == NULL) {
            if (PyErr_Occurred()) goto error;
            break;
        }
        int state = lane_plan(plan);
        if (state < 0) goto error;
        if (state == 0) break;
        PyObject *outcome = NULL;
        if (state == 2) {
            PyObject *okey = hold(&h, PyTuple_Pack(3, d, command, payload));
            if (okey == NULL) goto error;
            outcome = PyDict_GetItemWithError(outcomes, okey);
            if (outcome == NULL) {
                if (PyErr_Occurred()) goto error;
                break;
            }
        }
        PyObject *spec = PyTuple_GET_ITEM(content, 0);
        PyObject *counts = PyDict_GetItemWithError(d == c2s ? sent : seen, command);
        if (counts == NULL) {
            if (PyErr_Occurred()) goto error;
            break;
        }
        /* the pairing's part, checked first */
        PyObject *cstate = NULL, *expects = NULL, *p = NULL, *request = NULL, *req_rec = NULL, *pair_outcome = NULL;
        PyObject *req_counts = NULL, *waiting = NULL, *req_seq = NULL;
        int asks = 0, pair_state = 1;
        if (d == c2s) {
            if (spec != Py_None) {
                PyObject *kind = hold(&h, PyObject_GetAttr(spec, s_kind));
                if (kind == NULL) goto error;
                int is_request = PyObject_RichCompareBool(kind, s_request_kind, Py_EQ);
                if (is_request < 0) goto error;
                if (is_request) {
                    PyObject *by = hold(&h, PyObject_GetAttr(spec, s_replies_by));
                    if (by == NULL) goto error;
                    if (by != Py_None) break; /* the replies depend on the payload: Python */
                    expects = hold(&h, PyObject_GetAttr(spec, s_replies));
                    if (expects == NULL) goto error;
                    int none = lane_empty(expects);
                    if (none < 0) goto error;
                    asks = !none;
                }
            }
            if (asks) {
                cstate = PyDict_GetItemWithError(conns, conn);
                if (cstate == NULL) {
                    if (PyErr_Occurred()) goto error;
                    break;
                }
                waiting = hold(&h, PyObject_GetAttr(cstate, s_pending));
                if (waiting == NULL) goto error;
                if (!PyList_Check(waiting)) break;
            }
        } else {
            cstate = PyDict_GetItemWithError(conns, conn);
            if (cstate == NULL) {
                if (PyErr_Occurred()) goto error;
                break;
            }
            PyObject *forgotten = hold(&h, PyObject_GetAttr(cstate, s_forgotten));
            PyObject *expired = hold(&h, PyObject_GetAttr(cstate, s_expired));
            PyObject *doubts = hold(&h, PyObject_GetAttr(cstate, s_doubts));
            waiting = hold(&h, PyObject_GetAttr(cstate, s_pending));
            if (forgotten == NULL || expired == NULL || doubts == NULL || waiting == NULL) goto error;
            int a = lane_empty(forgotten), b = lane_empty(expired), c = lane_empty(doubts);
            if (a < 0 || b < 0 || c < 0) goto error;
            if (!a || !b || !c || !PyList_Check(waiting) || PyList_GET_SIZE(waiting) != 1) break;
            p = PyList_GET_ITEM(waiting, 0);
            PyObject *p_expects = hold(&h, PyObject_GetAttr(p, s_expects));
            if (p_expects == NULL) goto error;
            int answers = PySequence_Contains(p_expects, command);
            if (answers < 0) goto error;
            if (!answers) break;
            request = hold(&h, PyObject_GetAttr(p, s_request));
            if (request == NULL) goto error;
            PyObject *req_error = hold(&h, PyObject_GetAttr(request, s_error));
            req_rec = hold(&h, PyObject_GetAttr(request, s_record));
            if (req_error == NULL || req_rec == NULL) goto error;
            if (req_error != Py_None || (PyObject *)Py_TYPE(req_rec) != record_cls) break;
            PyObject *req_item = *(PyObject **)((char *)req_rec + ro[4]);
            if (req_item == NULL || (PyObject *)Py_TYPE(req_item) != frame_cls) break;
            PyObject *req_command = *(PyObject **)((char *)req_item + fo[0]);
            PyObject *req_payload = *(PyObject **)((char *)req_item + fo[1]);
            PyObject *msg_command = hold(&h, PyObject_GetAttr(request, s_command));
            if (msg_command == NULL) goto error;
            PyObject *ppkey = hold(&h, PyTuple_Pack(2, msg_command, command));
            if (ppkey == NULL) goto error;
            PyObject *pair_plan = PyDict_GetItemWithError(pair_plans, ppkey);
            if (pair_plan == NULL) {
                if (PyErr_Occurred()) goto error;
                break;
            }
            pair_state = lane_plan(pair_plan);
            if (pair_state < 0) goto error;
            if (pair_state == 0) break;
            if (pair_state == 2) {
                PyObject *ckey = hold(&h, PyTuple_Pack(5, req_command, req_payload, command, payload, Py_False));
                if (ckey == NULL) goto error;
                pair_outcome = PyDict_GetItemWithError(outcomes, ckey);
                if (pair_outcome == NULL) {
                    if (PyErr_Occurred()) goto error;
                    break;
                }
            }
            req_counts = PyDict_GetItemWithError(sent, msg_command);
            if (req_counts == NULL && PyErr_Occurred()) goto error;
            req_seq = *(PyObject **)((char *)req_rec + ro[0]);
            if (req_seq == NULL) break;
        }
        /* every condition holds: the record, as the Python path does it */
        PyObject *skey = hold(&h, PyTuple_Pack(2, conn, d));
        if (skey == NULL || PyDict_SetItem(last, skey, t_o) < 0) goto error;
        if (PySet_GET_SIZE(gaps) > 0 && PySet_Discard(gaps, skey) < 0) goto error;
        if (outcome != NULL && lane_incr_attr(outcome, s_repeats) < 0) goto error;
        if (t > now) now = t;
        if (lane_incr_item(counts, d == c2s ? s_sent : s_seen) < 0) goto error;
        if (d == c2s) {
            if (asks) {
                PyObject *issues = PyTuple_GET_ITEM(content, 2), *deviations = PyTuple_GET_ITEM(content, 4);
                int has_issues = PyObject_IsTrue(issues), deviates = PyObject_IsTrue(deviations);
                if (has_issues < 0 || deviates < 0) goto error;
                int optional = spec == Py_None || has_issues || deviates; /* `not request.valid or deviations` */
                PyObject *msg = hold(&h, ((PyTypeObject *)message_cls)->tp_alloc((PyTypeObject *)message_cls, 0));
                if (msg == NULL) goto error;
                PyObject *mvals[7] = {rec, command, spec, PyTuple_GET_ITEM(content, 1), issues, PyTuple_GET_ITEM(content, 3),
                                      deviations};
                for (int k = 0; k < 7; k++) *(PyObject **)((char *)msg + mo[k]) = Py_NewRef(mvals[k]);
                PyObject *deadline = hold(&h, PyFloat_FromDouble(t + timeout));
                PyObject *pend = hold(&h, ((PyTypeObject *)pending_cls)->tp_alloc((PyTypeObject *)pending_cls, 0));
                if (deadline == NULL || pend == NULL) goto error;
                /* slots in order: deadline, doubt, expects, gap, optional, request, resolved */
                PyObject *pvals[7] = {deadline, Py_None, expects, Py_False, optional ? Py_True : Py_False, msg, Py_False};
                for (int k = 0; k < 7; k++) *(PyObject **)((char *)pend + po[k]) = Py_NewRef(pvals[k]);
                if (PyList_Append(waiting, pend) < 0) goto error;
                PyObject *r = hold(&h, PyObject_CallMethodOneArg(deadlines, s_append, pend));
                if (r == NULL) goto error;
            }
        } else {
            PyObject *gap_seq = hold(&h, PyObject_GetAttr(cstate, s_gap_seq));
            if (gap_seq == NULL) goto error;
            if (gap_seq != Py_None) {
                int after = PyObject_RichCompareBool(req_seq, gap_seq, Py_GT);
                if (after < 0 || (after && PyObject_SetAttr(cstate, s_gap_seq, Py_None) < 0)) goto error;
            }
            if (PyObject_SetAttr(p, s_resolved, Py_True) < 0 || PyList_SetSlice(waiting, 0, 1, NULL) < 0) goto error;
            PyObject *answered = hold(&h, PyObject_GetAttr(cstate, s_answered));
            if (answered == NULL) goto error;
            int newer = PyObject_RichCompareBool(req_seq, answered, Py_GT);
            if (newer < 0 || (newer && PyObject_SetAttr(cstate, s_answered, req_seq) < 0)) goto error;
            if (req_counts != NULL && lane_incr_item(req_counts, s_answered) < 0) goto error;
            if (pair_outcome != NULL && lane_incr_attr(pair_outcome, s_repeats) < 0) goto error;
        }
    }
    release(&h);
    {
        PyObject *new_now = PyFloat_FromDouble(now);
        if (new_now == NULL || PyList_SetItem(nowbox, 0, new_now) < 0) return NULL;
    }
    return PyLong_FromSsize_t(i);
error:
    release(&h);
    { /* the records done before the error moved the time: the engine's clock follows them */
#if PY_VERSION_HEX >= 0x030C0000
        PyObject *exc = PyErr_GetRaisedException();
#else
        PyObject *type, *value, *tb;
        PyErr_Fetch(&type, &value, &tb);
#endif
        PyObject *new_now = PyFloat_FromDouble(now);
        if (new_now == NULL || PyList_SetItem(nowbox, 0, new_now) < 0) PyErr_Clear();
#if PY_VERSION_HEX >= 0x030C0000
        PyErr_SetRaisedException(exc);
#else
        PyErr_Restore(type, value, tb);
#endif
    }
    return NULL;
}

static PyMethodDef methods[] = {
    {"add_frames", add_frames, METH_VARARGS, "Pack a run of whole valid frames into the MCAP chunk in progress."},
    {"json_valid", json_valid, METH_O, "True when the bytes are certainly strict UTF-8 JSON text."},
    {"crc32", crc32, METH_VARARGS, "zlib's CRC-32 of the bytes."},
    {"pcap_scan", pcap_scan, METH_VARARGS, "The TCP segments (or raw packets) of a run of whole pcap records."},
    {"pcapng_scan", pcapng_scan, METH_VARARGS, "The packets of a run of plain pcapng Enhanced Packet Blocks."},
    {"cut_frames", cut_frames, METH_VARARGS, "The whole valid frames at the start of a stream's bytes."},
    {"frame_row", frame_row, METH_VARARGS, "The decode --format jsonl line of a frame with a JSON payload, or None."},
    {"frame_rows", frame_rows, METH_VARARGS, "The decode --format jsonl lines of a run of frame records."},
    {"engine_lane", engine_lane, METH_VARARGS, "The check engine's records whose contents it judged before."},
    {"fill", (PyCFunction)(void (*)(void))fill, METH_FASTCALL, "An instance of a slotted class holding the values, without __init__."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__native(void) {
    crc_init();
    cls_init();
#ifdef HAVE_RUN
    kind_init();
#endif
    fill_layouts = PyDict_New();
    if (fill_layouts == NULL) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    if (PyModule_AddIntConstant(m, "DONE", DONE) < 0 || PyModule_AddIntConstant(m, "MORE", MORE) < 0 ||
        PyModule_AddIntConstant(m, "SLOW", SLOW) < 0 || PyModule_AddIntConstant(m, "CHANNEL", CHANNEL) < 0 ||
        PyModule_AddIntConstant(m, "CHECK", CHECK) < 0 || PyModule_AddIntConstant(m, "FULL", FULL) < 0 ||
        PyModule_AddIntConstant(m, "MAX_DEPTH", MAX_DEPTH) < 0 ||
        PyModule_AddIntConstant(m, "MAX_INT_DIGITS", MAX_INT_DIGITS) < 0 ||
        PyModule_AddIntConstant(m, "PCAP_MAX_CAPLEN", PCAP_MAX_CAPLEN) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
