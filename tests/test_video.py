"""Episode GIFs: the rendered frames of an evaluation's own episodes, and the report's index."""

import numpy as np

from ccrl.env.video import (
    FrameRecorder,
    first_copies,
    gif_frames,
    video_name,
    write_episode_videos,
    write_gif,
    write_video_index,
)
from ccrl.experiments.evaluation_config import EpisodesConfig, PolicyKind
from ccrl.experiments.rollouts import evaluate_on_map, make_eval_env
from ccrl.experiments.subjects import baseline

EPISODES = EpisodesConfig(episodes=3, max_steps=20)


def test_a_recorder_takes_the_rendered_frames_of_each_episode_up_to_its_end():
    subject = baseline(PolicyKind.random)
    plain, _, _ = evaluate_on_map(subject, "tiny/box", EPISODES, seed=3)
    recorder = FrameRecorder(first_copies(EPISODES.episodes))
    metrics, _, env = evaluate_on_map(subject, "tiny/box", EPISODES, seed=3, recorder=recorder)
    for name in plain:  # the same episodes with or without frames taken
        np.testing.assert_array_equal(plain[name], metrics[name])

    episodes = recorder.episodes(metrics["length"])
    assert [len(frames) for frames in episodes] == [int(n) + 1 for n in metrics["length"]]
    fresh = make_eval_env("tiny/box", EPISODES, 3, subject.sensing)
    fresh.reset()
    for index, frames in enumerate(episodes):
        np.testing.assert_array_equal(frames[0], fresh.base_env.render(index))
    # The rollout stops at the last copy's end, so that copy's final state is still there.
    last = int(np.argmax(metrics["length"]))
    np.testing.assert_array_equal(episodes[last][-1], env.base_env.render(last))


def test_a_gif_plays_every_frame_exactly_for_one_frame_time(tmp_path):
    recorder = FrameRecorder(first_copies(EPISODES.episodes))
    metrics, _, _ = evaluate_on_map(baseline(PolicyKind.random), "tiny/box", EPISODES, seed=0,
                                    recorder=recorder)
    for index, frames in enumerate(recorder.episodes(metrics["length"])):
        path = write_gif(tmp_path / f"episode{index}.gif", frames)
        np.testing.assert_array_equal(gif_frames(path), frames)
    # Two identical frames (a step into a wall) are stored once, shown twice as long.
    frames = np.zeros((3, 4, 4, 3), dtype=np.uint8)
    frames[2] = 255
    np.testing.assert_array_equal(gif_frames(write_gif(tmp_path / "still.gif", frames)), frames)


def test_video_names_are_file_names_and_the_report_index_links_each_gif(tmp_path):
    assert video_name("ccppo seed=1 (/a/b.pt)", "tiny/box", 0) == \
        "ccppo_seed=1_a_b.pt__tiny_box__0.gif"
    frames = np.zeros((2, 4, 4, 3), dtype=np.uint8)
    frames[1] = 255
    run = tmp_path / "sweep" / "eval"
    written = write_episode_videos(run, "frontier", "tiny/box", [frames, frames])
    assert [path.name for path in written] == ["frontier__tiny_box__0.gif",
                                              "frontier__tiny_box__1.gif"]
    out = tmp_path / "sweep" / "report"
    out.mkdir()
    assert write_video_index(tmp_path / "sweep", out) == [out / "videos.md"]
    text = (out / "videos.md").read_text()
    assert "(../eval/videos/frontier__tiny_box__0.gif)" in text
    assert "(../eval/videos/frontier__tiny_box__1.gif)" in text
    assert write_video_index(tmp_path / "sweep" / "report", out) == []  # no GIFs, no index
