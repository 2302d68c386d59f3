#!/usr/bin/env bash
# The game's browser tests drive Debian's chromium through chromium-driver (selenium). Install
# them when they are missing and this is root; otherwise say once that those tests will skip.
set -eo pipefail
if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then
    exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] browser installing chromium and chromium-driver (apt-get)"
    if apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 \
        || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium chromium-driver >/dev/null 2>&1; }; then
        exit 0
    fi
    echo "[setup] browser could not install chromium and chromium-driver: the browser tests will be skipped"
else
    echo "[setup] browser chromium or chromium-driver missing and not root: the browser tests will be skipped"
fi
