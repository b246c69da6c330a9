"""Generated gRPC stubs of proto/uavdc (see scripts/gen_proto.sh)."""
