/*
 * test_quote.c - what a message may quote of a value from outside: at
 * most 40 printable characters, the rest cut with "...", control and
 * non-ASCII bytes as '?'; and the CSV time field at its limits (a time
 * beyond int64 nanoseconds once parsed as a negative one, "." as 0).
 */
#include "quote.h"
#include "unit.h"

#include <string.h>

static void test_quote_text(void)
{
    char b[64];
    CHECK(strcmp(quote_text("plain", b, sizeof b), "plain") == 0);
    CHECK(strcmp(quote_text("a\nb\tc\x7f\xc3\xa9", b, sizeof b), "a?b?c???") == 0);
    const char *longer = "0123456789012345678901234567890123456789XYZ";
    CHECK(strcmp(quote_text(longer, b, sizeof b),
                 "0123456789012345678901234567890123456789...") == 0);
    /* exactly 40: nothing cut */
    CHECK(strcmp(quote_text("0123456789012345678901234567890123456789", b, sizeof b),
                 "0123456789012345678901234567890123456789") == 0);
    /* a small buffer: cut to fit, always terminated, never past it */
    char s[8];
    memset(s, 'x', sizeof s);
    quote_text("abcdefghijkl", s, 6);
    CHECK(strcmp(s, "abcde") == 0 && s[6] == 'x');
    CHECK(strcmp(quote_text("", b, sizeof b), "") == 0);
    s[0] = 'x';
    quote_text("abc", s, 0);
    CHECK(s[0] == 'x');
}

static void test_time_limits(void)
{
    char b[40];
    int64_t ns;
    csv_format_time(b, sizeof b, 0);
    CHECK(strcmp(b, "0.000000000") == 0);
    csv_format_time(b, sizeof b, -1);
    CHECK(strcmp(b, "-0.000000001") == 0);
    csv_format_time(b, sizeof b, INT64_MAX);
    CHECK(strcmp(b, "9223372036.854775807") == 0);
    CHECK(csv_parse_time(b, &ns) == 0 && ns == INT64_MAX);
    CHECK(csv_parse_time(" 1.25 ", &ns) == 0 && ns == 1250000000LL);
    CHECK(csv_parse_time("+.5", &ns) == 0 && ns == 500000000LL);
    /* past int64 nanoseconds: refused, never wrapped */
    CHECK(csv_parse_time("9223372036.854775808", &ns) != 0);
    CHECK(csv_parse_time("-9223372036.854775808", &ns) != 0);
    CHECK(csv_parse_time("9223372037", &ns) != 0);
    CHECK(csv_parse_time("90000000000", &ns) != 0);
    CHECK(csv_parse_time("99999999999999999999999", &ns) != 0);
    CHECK(csv_parse_time("-9223372036.854775807", &ns) == 0 && ns == -INT64_MAX);
    CHECK(csv_parse_time("1 2", &ns) != 0);
    CHECK(csv_parse_time("-", &ns) != 0);
    /* no digit at all: not time 0 (it was) */
    ns = 42;
    CHECK(csv_parse_time(".", &ns) == -1 && ns == 42);
    CHECK(csv_parse_time("-.", &ns) == -1 && csv_parse_time(" . ", &ns) == -1);
    CHECK(csv_parse_time("+", &ns) == -1 && csv_parse_time("", &ns) == -1);
    CHECK(csv_parse_time("5.", &ns) == 0 && ns == 5000000000LL);
    CHECK(csv_parse_time(".000000001", &ns) == 0 && ns == 1);
    /* too big is told apart from no number (and, under UBSan, computed
     * without a signed overflow) */
    CHECK(csv_parse_time("9999999999", &ns) == -2);
    CHECK(csv_parse_time("-9999999999.5", &ns) == -2);
    CHECK(csv_parse_time("9223372036.854775808", &ns) == -2);
    CHECK(csv_parse_time("99999999999999999999999999999999999999.9", &ns) == -2);
    CHECK(csv_parse_time("9999999999x", &ns) == -1);
}

int main(void)
{
    UNIT_RUN(test_quote_text);
    UNIT_RUN(test_time_limits);
    return unit_summary("test_quote");
}
