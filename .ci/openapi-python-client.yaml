# openapi-python-client settings for .ci/contract: the SVG plots and the OSI protobuf body
# are bytes to the client (its generator has no type for those media types), no formatter.
post_hooks: []
content_type_overrides:
  image/svg+xml: application/octet-stream
  application/x-protobuf; proto=osi3.GroundTruth: application/octet-stream
