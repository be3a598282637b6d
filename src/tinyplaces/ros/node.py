"""The live ROS 1 node: camera frames in, the room out (``tinyplaces node MODEL --topic T``).

Subscribes to a camera topic (``sensor_msgs/Image``, or ``sensor_msgs/CompressedImage``
with ``compressed``) and publishes, for every frame it processes::

    ~posterior   std_msgs/String   JSON: {"stamp": header stamp (s), "classes": [rooms],
                                          "probabilities": [...], "decision": ...,
                                          "accepted": bool}
    ~place       std_msgs/String   the decision: a room, "unknown" (below the threshold)
                                   or "novel" (when the model can tell novelty)

(``~`` is the node's name, ``/tinyplaces`` by default: ``/tinyplaces/place``). A frame
that cannot be decoded is published on ``~posterior`` with ``"decision": "skipped"`` and
its ``"error"``, and not on ``~place``; the node's log warns of it (at most every 10 s)
and the stats count it (``skipped``). A header stamp of zero (a camera driver that does
not stamp) is replaced by the time the message arrives, as the bag loader takes the time
the bag recorded it. There is no standard typed message for a posterior
over named classes in ROS 1's common messages (``vision_msgs`` is not packaged in Debian),
hence the JSON.

The frames go through :class:`tinyplaces.recognition.online.FrameWorker`: the
subscriber's callback only hands the message over, and a frame that arrives while the
previous one is processed replaces the one waiting (a queue of one), so the latency never
grows when the camera is faster than the recognizer, and every frame replaced is counted
(``dropped`` in the stats). rospy's own subscriber queue is left unbounded for that
reason: the callback returns at once, so nothing waits there, and a frame rospy dropped
would be dropped uncounted. Its socket buffer holds a few full images (rospy's default
64 KiB splits an image over many reads).

Parameters (ROS private parameters, e.g. ``_threshold:=0.7`` on the command line or
``rosparam set /tinyplaces/threshold 0.7``; the command's options win over them):
``~threshold`` (default: the model's, 0.55), ``~temporal`` (default true: the HMM filter),
``~max_gap`` (seconds; a longer gap between stamps starts a new run; a stamp going back,
as when a bag is played again, always does), ``~engine`` (``tinyplaces``, the default, or
``onnxruntime``: the model's ONNX graph computes each frame, see
:class:`~tinyplaces.recognition.online.OnlineRecognizer`).
"""

import json

from tinyplaces.exceptions import InputError
from tinyplaces.recognition.online import FrameWorker, OnlineRecognizer, posterior_json
from tinyplaces.ros import import_rospy

__all__ = ["run_node"]

_BUFF_SIZE = 2**24  # bytes: a few full-size images


def _param(rospy, name, given, default):
    """The command's option when given, else the private parameter ``~name``."""
    return given if given is not None else rospy.get_param(f"~{name}", default)


def run_node(model_path, topic, *, compressed=None, threshold=None, temporal=None,
             max_gap=None, engine=None, name="tinyplaces", argv=None, stats_path=None):
    """Run the node until ROS shuts it down (Ctrl-C, ``rosnode kill``); returns its stats.

    Parameters
    ----------
    model_path : str or Path
        A model saved by ``tinyplaces train`` (softmax head).
    topic : str
        The camera topic.
    compressed : bool, optional
        ``sensor_msgs/CompressedImage`` (True) or ``sensor_msgs/Image`` (False); None:
        compressed when the topic's name ends in ``/compressed``.
    threshold, temporal, max_gap, engine : optional
        See the module notes; None reads the private parameters.
    name : str, default="tinyplaces"
        The node's name.
    argv : list of str, optional
        ROS remappings and ``_param:=value`` arguments for ``rospy.init_node``.
    stats_path : str or Path, optional
        Write the stats as JSON there when the node stops.

    Returns
    -------
    dict
        ``received``, ``processed``, ``dropped`` (frames replaced while waiting), and
        ``latency_median_ms`` / ``latency_p99_ms`` (callback to published), and the
        ``engine`` that computed the frames.
    """
    rospy, sensor_msgs, std_msgs = import_rospy()
    from tinyplaces.tasks import load_recognizer

    model = load_recognizer(model_path)
    if compressed is None:
        compressed = topic.rstrip("/").endswith("/compressed")
    import rosgraph  # a dependency of rospy

    if not rosgraph.is_master_online():  # rospy.init_node would wait for it in silence
        raise InputError(f"No ROS master at {rosgraph.get_master_uri()}: start it with "
                         "roscore (or set ROS_MASTER_URI to the robot's).")
    rospy.init_node(name, argv=argv, anonymous=False)
    threshold = _param(rospy, "threshold", threshold, None)
    temporal = _param(rospy, "temporal", temporal, True)
    max_gap = _param(rospy, "max_gap", max_gap, None)
    engine = _param(rospy, "engine", engine, "tinyplaces")
    try:
        recognizer = OnlineRecognizer(model, threshold=threshold, temporal=bool(temporal),
                                      max_gap=max_gap, engine=engine)
    except InputError:
        rospy.signal_shutdown("bad parameters")
        raise
    String = std_msgs.String
    pub_posterior = rospy.Publisher("~posterior", String, queue_size=10)
    pub_place = rospy.Publisher("~place", String, queue_size=10)

    def publish(result):
        try:
            pub_posterior.publish(String(data=posterior_json(result)))
            if result.decision != "skipped":
                pub_place.publish(String(data=result.decision))
            else:   # nothing on ~place: say why, at most every 10 s
                rospy.logwarn_throttle(10, f"tinyplaces: a frame was skipped (stamp "
                                           f"{result.stamp}): {result.error}")
        except rospy.ROSException:
            if not rospy.is_shutdown():  # topics close at shutdown: the frame is moot
                raise

    worker = FrameWorker(recognizer, publish).start()

    def on_frame(msg):
        # an unstamped frame: its arrival time (the loader takes the bag's record time)
        worker.submit(msg, msg.header.stamp.to_sec() or rospy.get_time())

    kind = sensor_msgs.CompressedImage if compressed else sensor_msgs.Image
    rospy.Subscriber(topic, kind, on_frame, queue_size=None, buff_size=_BUFF_SIZE,
                     tcp_nodelay=True)
    rospy.loginfo("tinyplaces: %s (%s) -> %s, %s; rooms %s, threshold %s, filter %s",
                  topic, kind._type, pub_place.resolved_name, pub_posterior.resolved_name,
                  ", ".join(map(str, recognizer.classes_)), recognizer.threshold,
                  "on" if recognizer.temporal else "off")
    try:
        while not rospy.is_shutdown() and worker.error is None:
            rospy.sleep(0.1)
    except rospy.ROSInterruptException:  # shut down while sleeping
        pass
    finally:
        worker.stop()
        stats = {**worker.stats(), "engine": recognizer.engine}
        rospy.loginfo("tinyplaces: %s", json.dumps(stats))
        if stats_path is not None:
            with open(stats_path, "w", encoding="utf-8") as fh:
                json.dump(stats, fh)
    if worker.error is not None:  # publishing failed: a bug, with its traceback
        rospy.signal_shutdown(f"error: {worker.error}")
        raise worker.error
    return stats
