# tf2_msgs TFMessage (jazzy): the message of /tf and /tf_static.
geometry_msgs/TransformStamped[] transforms
