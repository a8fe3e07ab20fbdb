#!/usr/bin/env bash
# Builds the Crazyflie firmware's own Python bindings (the SWIG module `cffirmware`) at a named commit, for the
# CF2 platform, with the firmware's own `make cf2_defconfig` and `make bindings_python`, and prints the folder
# to put on PYTHONPATH. tools/firmware_golden_vectors.py imports that module to write tests/data/firmware_golden.npz.
#
#   tools/build_firmware_bindings.sh [options]
#
#   option                 environment variable        default
#   ---------------------  --------------------------  ----------------------------------------------------------
#   --commit SHA           CF_FIRMWARE_COMMIT          2a18fc299d7b48cf094d26c38a79f33dec64b5d7
#   --source URL|PATH      CF_FIRMWARE_SOURCE          https://github.com/bitcraze/crazyflie-firmware
#   --cmsis-source URL|P   CF_FIRMWARE_CMSIS_SOURCE    the URL the commit's .gitmodules names for vendor/CMSIS
#   --build-dir DIR        CF_FIRMWARE_BUILD_DIR       build/crazyflie-firmware (git-ignored) in this project
#   --python PYTHON        PYTHON                      python3: the interpreter the module is built for
#
# The source may be a URL, a local clone or a bare mirror. The bindings need one submodule, vendor/CMSIS (its DSP
# sources); the others (FreeRTOS, cmock, unity, libdw1000) are for the firmware image and are not fetched. SWIG
# comes from the package registry (`pip install swig`, into --python's environment) when no `swig` is on PATH.
# The firmware (GPL) stays in the build folder: nothing of it is written anywhere else.
set -euo pipefail

commit="${CF_FIRMWARE_COMMIT:-2a18fc299d7b48cf094d26c38a79f33dec64b5d7}"
source="${CF_FIRMWARE_SOURCE:-https://github.com/bitcraze/crazyflie-firmware}"
cmsis_source="${CF_FIRMWARE_CMSIS_SOURCE:-}"
project_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${CF_FIRMWARE_BUILD_DIR:-$project_dir/build/crazyflie-firmware}"
python="${PYTHON:-python3}"

usage() { sed -n '2,18p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "build_firmware_bindings: $*" >&2; exit 1; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --commit) commit="${2:?--commit needs a commit}"; shift 2 ;;
        --source) source="${2:?--source needs a URL or a path}"; shift 2 ;;
        --cmsis-source) cmsis_source="${2:?--cmsis-source needs a URL or a path}"; shift 2 ;;
        --build-dir) build_dir="${2:?--build-dir needs a folder}"; shift 2 ;;
        --python) python="${2:?--python needs an interpreter}"; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done

for tool in git make cc; do
    command -v "$tool" >/dev/null || die "'$tool' is not on PATH: install it (the build compiles C with the host's cc)"
done
command -v "$python" >/dev/null || die "no interpreter '$python': pass --python /path/to/python"
"$python" -c "import setuptools" 2>/dev/null || die "$python has no setuptools: $python -m pip install setuptools"

# A local path is cloned as it is; a relative one is taken from the current folder.
if [[ -e "$source" ]]; then source="$(cd "$source" && pwd)"; fi
if [[ -n "$cmsis_source" && -e "$cmsis_source" ]]; then cmsis_source="$(cd "$cmsis_source" && pwd)"; fi

firmware_dir="$build_dir/firmware"
if [[ -d "$firmware_dir/.git" ]]; then
    echo "== reusing the clone in $firmware_dir (fetching $commit from $source if missing)"
    git -C "$firmware_dir" cat-file -e "$commit^{commit}" 2>/dev/null || git -C "$firmware_dir" fetch "$source"
else
    echo "== cloning $source into $firmware_dir"
    mkdir -p "$build_dir"
    git clone --no-checkout "$source" "$firmware_dir"
fi
git -C "$firmware_dir" cat-file -e "$commit^{commit}" 2>/dev/null \
    || die "commit $commit is not in $source: pass --commit with one of its commits"
git -C "$firmware_dir" -c advice.detachedHead=false checkout "$commit" \
    || die "$firmware_dir has local changes that $commit would overwrite: remove the folder or pass another --build-dir"
rm -rf "$firmware_dir/build"  # the previous module and its config: a rebuild from the commit's files

echo "== submodule vendor/CMSIS"
git -C "$firmware_dir" submodule init vendor/CMSIS
if [[ -n "$cmsis_source" ]]; then
    git -C "$firmware_dir" config submodule.vendor/CMSIS.url "$cmsis_source"
fi
# A local path as a submodule URL needs the file protocol allowed (git >= 2.38.1 refuses it by default). A
# submodule already at the commit's recorded revision is left as it is.
git -C "$firmware_dir" -c protocol.file.allow=always submodule update vendor/CMSIS \
    || die "vendor/CMSIS did not check out from ${cmsis_source:-its .gitmodules URL}: pass --cmsis-source with a complete clone"

if ! command -v swig >/dev/null; then
    scripts_dir="$("$python" -c 'import sysconfig; print(sysconfig.get_path("scripts"))')"
    if [[ ! -x "$scripts_dir/swig" ]]; then
        echo "== no swig on PATH: $python -m pip install swig"
        "$python" -m pip install swig
    fi
    export PATH="$scripts_dir:$PATH"
fi
echo "== $(swig -version | grep -i 'SWIG Version')"

echo "== make cf2_defconfig && make bindings_python"
make -C "$firmware_dir" cf2_defconfig
make -C "$firmware_dir" bindings_python PYTHON="$python"

module_dir="$firmware_dir/build"
PYTHONPATH="$module_dir" "$python" -c "import cffirmware" \
    || die "the module built but does not import with $python: see the make output above"
echo "== cffirmware built at commit $commit; put it on PYTHONPATH:"
echo "$module_dir"
