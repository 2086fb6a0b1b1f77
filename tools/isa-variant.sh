#!/bin/sh
# isa-variant.sh V OUT OBJ... - one instruction-set variant of the core
# (Makefile, "instruction-set variants"): the objects linked into one
# relocatable object OUT whose only global symbols are the C API renamed
# fkf_V_* (fkf_create -> fkf_V_create; core/dispatch/fkf_dispatch.cpp
# calls them).
#
# Why not just rename the C API: every Eigen and libstdc++ template
# instance (and inline function) is a weak symbol in a COMDAT group,
# and the final link keeps one copy per name - possibly the AVX-512 one
# for the baseline code.  So the groups are dissolved within the variant
# (ld -r --force-group-allocation keeps the first copy of each, as a final
# link does) and every global but the C API is made local; what objcopy
# cannot make local (STB_GNU_UNIQUE: the function-local statics of inline
# functions) is renamed fkf_V.NAME, so each variant keeps its own.
set -eu
v=$1 out=$2
shift 2
tmp=$out.tmp
trap 'rm -f "$tmp".*' EXIT
${LD:-ld} -r --force-group-allocation -o "$tmp.o" "$@"
api() { nm -g --defined-only "$1" | awk '$3 ~ /^fkf_/ { print $3 }'; }
api "$tmp.o" > "$tmp.keep"
[ -s "$tmp.keep" ] || { echo "$0: $v: no fkf_ function in $*" >&2; exit 1; }
objcopy --keep-global-symbols="$tmp.keep" "$tmp.o" "$tmp.local.o"
nm -g --defined-only "$tmp.local.o" | awk -v v="$v" '
    $3 ~ /^fkf_/ { print $3, "fkf_" v "_" substr($3, 5); next }
    { print $3, "fkf_" v "." $3 }' > "$tmp.map"
objcopy --redefine-syms="$tmp.map" "$tmp.local.o" "$tmp.out.o"
# what the dispatch relies on: no global name of one variant that another
# (or the rest of the program) also defines
bad=$(nm -g --defined-only "$tmp.out.o" | awk -v v="$v" \
    'index($3, "fkf_" v "_") != 1 && index($3, "fkf_" v ".") != 1 { print $3 }')
[ -z "$bad" ] || { echo "$0: $v: global symbols left: $bad" >&2; exit 1; }
mv "$tmp.out.o" "$out"
