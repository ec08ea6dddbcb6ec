#!/bin/sh
# sumo-pf validate on the evaluation scenes (report only: nothing here chooses a setting).
# Every command with its defaults; scenes, types and pages go to $OUT (default /tmp/validate).
# Every scene carries its road's posted limit (65 mph, NGSIM's freeways and CommonRoad US-101),
# which validate gives the study's lanes (one study per scene).
# Run from the repository root: sh docs/validate-example/run.sh
# EXPORT: extra export-vtypes options (default none; e.g. EXPORT="--equilibrium filter" TYPES=filter,
# the former default of summary_filter.txt: TYPES names its type files and pages apart, the scenes are shared)
set -e
OUT=${OUT:-/tmp/validate}
EXPORT=${EXPORT:-}
TYPES=${TYPES:-types}
DATA=${DATA:-../shared/data}
mkdir -p "$OUT"; [ "$TYPES" = types ] || mkdir -p "$OUT/$TYPES"
scene() {  # name, input(s) and convert options
    name=$1; shift
    [ -d "$OUT/$name" ] || sumo-pf convert "$@" --out "$OUT/$name"
    [ -f "$OUT/$name.drivers.csv" ] ||
        sumo-pf estimate --scenario "$OUT/$name" --out "$OUT/$name.drivers.csv" --force
    [ -f "$OUT/$name.$TYPES.xml" ] ||
        sumo-pf export-vtypes "$OUT/$name.drivers.csv" --scenario "$OUT/$name" --out "$OUT/$name.$TYPES.xml" $EXPORT --force
    page="$OUT/v-$name"; [ "$TYPES" = types ] || page="$OUT/$TYPES/v-$name"
    [ -f "$page/metrics.json" ] ||
        sumo-pf validate --scenario "$OUT/$name" --types "$OUT/$name.$TYPES.xml" --out "$page" --force
}
# I-80, 16:00-16:15 (Coifman-Li), the first 120 s of the file's own clock
scene i80cl "$DATA/ngsim/i80-0400-0415_camera6_coifman-li_part1.csv" --time-range 0:120
# the US-101 CommonRoad scenes (USA_US101-1 has no estimable driver: export-vtypes refuses it)
for f in "$DATA"/commonroad/us101/USA_US101-*_1_T-1.xml; do
    n=$(basename "$f" _1_T-1.xml | sed 's/USA_US101-/us101-/')
    [ "$n" = us101-1 ] && continue
    scene "$n" "$f"
done
