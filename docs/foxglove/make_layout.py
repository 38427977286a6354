"""Write bsrtrack.layout.json, the Foxglove layout for serve, SITL and run logs.

    python docs/foxglove/make_layout.py        # needs foxglove-sdk

Built with foxglove-sdk's own layout classes (``foxglove.layouts``): a 3D
panel (the path, the robot, the reference point and the thrusts of
``/foxglove/scene``, the poses of ``/foxglove/pose`` and ``/foxglove/sitl/pose``),
a plot of the tracking error and of serve's compute time and pose age, the
failsafe log (``/foxglove/log``) and the last reply in raw form.
"""

from pathlib import Path


def layout():
    import foxglove.layouts as fl
    scene = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    topics = {"/foxglove/scene": scene, "/foxglove/sitl/scene": scene,
              "/foxglove/run/scene": scene,
              "/foxglove/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow",
                                                                 color="#0072B2"),
              "/foxglove/sitl/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow",
                                                                      color="#009E73"),
              "/foxglove/run/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow",
                                                                     color="#009E73")}
    three = fl.ThreeDeePanel(title="robot, path, thrusts", config=fl.ThreeDeeConfig(
        topics=topics, follow_tf="world", follow_mode="follow-none"))
    plot = fl.PlotPanel(title="e_d [m], compute and pose age [s]", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value="/sitl/period.e_d", label="e_d (SITL)", enabled=True),
        fl.PlotSeries(value="/run/period.e_d", label="e_d (run)", enabled=True),
        fl.PlotSeries(value="/bsrtrack/period.compute", label="compute (serve)", enabled=True),
        fl.PlotSeries(value="/bsrtrack/period.age", label="pose age (serve)", enabled=True)]))
    log = fl.LogPanel(title="failsafes", config=fl.LogConfig(topic_to_render="/foxglove/log"))
    raw = fl.RawMessagesPanel(title="last reply",
                              config=fl.RawMessagesConfig(topic_path="/bsrtrack/period"))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=plot), fl.SplitItem(content=log),
            fl.SplitItem(content=raw)]))]))


PATH = Path(__file__).with_name("bsrtrack.layout.json")


def text():
    """The layout file's text (foxglove-sdk's JSON, indented)."""
    import json
    return json.dumps(json.loads(layout().to_json()), indent=1) + "\n"


if __name__ == "__main__":
    PATH.write_text(text())
    print(f"wrote {PATH}")
