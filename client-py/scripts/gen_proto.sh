#!/usr/bin/env bash
# Regenerates the committed Python stubs of proto/uavdc/v1/env.proto.
#
#   scripts/gen_proto.sh            # writes client-py/uavdc/_proto/uavdc/v1/
#   scripts/gen_proto.sh OUT_DIR    # writes OUT_DIR/uavdc/v1/ (the drift test uses this)
#
# Needs grpcio-tools in the Python named by $PYTHON (default: python3). The generated
# env_pb2_grpc.py imports `uavdc.v1.env_pb2`, which does not exist inside the package; the import
# is rewritten to a relative one so the stubs work as `uavdc._proto.uavdc.v1`.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
client="$(dirname "$here")"
proto_root="$(cd "$client/../proto" && pwd)"
python="${PYTHON:-python3}"
out_root="${1:-$client/uavdc/_proto}"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

"$python" -m grpc_tools.protoc \
    -I "$proto_root" \
    --python_out="$tmp" \
    --pyi_out="$tmp" \
    --grpc_python_out="$tmp" \
    uavdc/v1/env.proto

sed -i 's/^from uavdc\.v1 import env_pb2 as /from . import env_pb2 as /' "$tmp/uavdc/v1/env_pb2_grpc.py"
if grep -q '^from uavdc\.v1' "$tmp/uavdc/v1/env_pb2_grpc.py"; then
    echo "gen_proto.sh: could not rewrite the import of env_pb2 in env_pb2_grpc.py" >&2
    exit 1
fi

mkdir -p "$out_root/uavdc/v1"
for f in env_pb2.py env_pb2.pyi env_pb2_grpc.py; do
    cp "$tmp/uavdc/v1/$f" "$out_root/uavdc/v1/$f"
done
for d in "$out_root" "$out_root/uavdc" "$out_root/uavdc/v1"; do
    [ -f "$d/__init__.py" ] || printf '"""Generated gRPC stubs of proto/uavdc (see scripts/gen_proto.sh)."""\n' > "$d/__init__.py"
done
echo "gen_proto.sh: wrote $out_root/uavdc/v1/{env_pb2.py,env_pb2.pyi,env_pb2_grpc.py}"
