# Parameters of the encoder service (ros2 run dkmpc_model encoder --ros-args --params-file ... -p model:=PATH).
# The model path has no default: it is required, given on the command line.
/**:
  ros__parameters:
    encode_service: dkmpc/encode     # dkmpc_msgs/srv/Encode
    decode_service: dkmpc/decode     # dkmpc_msgs/srv/Decode
    info_topic: dkmpc/model_info     # std_msgs/String JSON, transient-local
    max_batch: 100000                 # largest batch per request
