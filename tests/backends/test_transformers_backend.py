"""The transformers backend on a tiny randomly initialised LLaVA model built in the test."""

from __future__ import annotations

import pytest

from failbench_hf.eval.backends.base import BackendError, ModelResponse
from failbench_hf.eval.backends.hf_messages import (
    to_hf_messages,
    to_plain_prompt,
    video_metadata,
    video_parts,
)
from failbench_hf.eval.backends.reasoning import split_reasoning
from failbench_hf.eval.backends.registry import create_backend

from . import tiny_vlm
from .requests_factory import request

pytest.importorskip("torch")
pytest.importorskip("transformers")
pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory: pytest.TempPathFactory):
    return tiny_vlm.build(tmp_path_factory.mktemp("tiny-llava"))


@pytest.fixture(scope="module")
def backend(model_dir):
    # Strings, as they come from --model-args.
    b = create_backend("transformers", {"model": str(model_dir), "batch_size": "2"})
    yield b
    b.close()


GREEDY = {"max_new_tokens": 6, "do_sample": False}


def test_one_response_per_request_with_images(backend) -> None:
    reqs = [
        request("a", images=1, generation=GREEDY),
        request("b", images=2, generation=GREEDY, system="you judge the robot"),
        request("c", images=0, video_frames=3, generation=GREEDY),
    ]
    results = backend.generate(reqs)
    assert [type(r) for r in results] == [ModelResponse] * 3
    vocab = set(tiny_vlm.WORDS)
    for r in results:
        assert r.text and set(r.text.split()) <= vocab  # decoded words of the tiny vocabulary
        assert 1 <= r.output_tokens <= 6 and r.latency_s > 0
    # Prompt lengths follow the images: each one expands to IMAGE_TOKENS placeholder tokens.
    a, b, c = (r.input_tokens for r in results)
    assert b - a > tiny_vlm.IMAGE_TOKENS  # one more image plus the system turn
    assert c - a == 2 * tiny_vlm.IMAGE_TOKENS  # the 3-frame video went as 3 images
    assert backend.describe()["model_class"] == "LlavaForConditionalGeneration"
    assert backend.describe()["prompt_format"] == "chat"  # auto: the processor has a template


def test_batched_equals_one_by_one(model_dir, backend) -> None:
    # Left padding must not change greedy answers: prompts of different lengths in one batch.
    reqs = [request(f"s{i}", images=1 + i % 2, generation=GREEDY) for i in range(4)]
    batched = [r.text for r in backend.generate(reqs)]
    single = create_backend("transformers", {"model": str(model_dir), "batch_size": 1})
    try:
        one_by_one = [single.generate([r])[0].text for r in reqs]
    finally:
        single.close()
    assert batched == one_by_one
    # The backend pads on the left itself, whatever side the tokenizer was left at.
    backend.tokenizer.padding_side = "right"
    try:
        assert [r.text for r in backend.generate(reqs)] == one_by_one
    finally:
        backend.tokenizer.padding_side = "left"


def test_sampling_follows_the_seed(backend) -> None:
    gen = {"max_new_tokens": 8, "temperature": 1.5, "top_k": 20, "seed": 7}
    first = backend.generate([request("x", generation=gen)])[0].text
    again = backend.generate([request("x", generation=gen)])[0].text
    assert first == again
    others = {
        backend.generate([request("x", generation={**gen, "seed": s})])[0].text for s in range(6)
    }
    assert len(others) > 1  # sampling really samples


def test_mixed_settings_keep_order(backend) -> None:
    reqs = [
        request("g1", generation=GREEDY),
        request("s1", generation={"max_new_tokens": 3, "do_sample": True, "seed": 1}),
        request("g2", images=2, generation=GREEDY),
    ]
    results = backend.generate(reqs)
    assert [r.output_tokens <= (3 if i == 1 else 6) for i, r in enumerate(results)] == [True] * 3
    # Each answer is back at its own request: g2's prompt holds one image more than g1's and s1's.
    g1, s1, g2 = (r.input_tokens for r in results)
    assert g1 == s1 and g2 - g1 == tiny_vlm.IMAGE_TOKENS
    assert results[0].text == backend.generate([reqs[0]])[0].text


def test_stop_strings_end_the_answer(backend) -> None:
    base = backend.generate([request("t", generation=GREEDY)])[0]
    words = base.text.split()
    stop = words[1]
    stopped = backend.generate([request("t", generation={**GREEDY, "stop": stop})])[0]
    # Generation ends at the first occurrence of the stop word, which is cut from the answer (as
    # the OpenAI API and vLLM do) but counted among the generated tokens.
    assert stopped.text.split() == words[: words.index(stop)]
    assert stopped.output_tokens == words.index(stop) + 1


def test_special_reasoning_tags_keep_the_trace_out_of_the_answer(tmp_path) -> None:
    # A tokenizer that registers <think> / </think> as special tokens, as some thinking models do.
    model_dir = tiny_vlm.build(tmp_path / "thinking", extra_specials=("<think>", "</think>"))
    thinking = create_backend("transformers", {"model": str(model_dir)})
    try:
        tok = thinking.tokenizer
        ids = tok.convert_tokens_to_ids(["<think>", "the", "robot", "</think>", "yes", "</s>"])
        # Plain skip_special_tokens decoding drops the tags and runs the trace into the answer.
        assert tok.decode(ids, skip_special_tokens=True) == "the robot yes"
        assert split_reasoning(thinking.decode(ids)) == ("yes", "the robot")
        (result,) = thinking.generate([request("t", generation=GREEDY)])
        assert "<think>" not in result.text and "</think>" not in result.text
    finally:
        thinking.close()


def test_video_as_video_hands_over_the_decoded_frames_never_the_file() -> None:
    req = request("v", images=0, video_frames=2, video_path="/clips/v.mp4")
    (message,) = to_hf_messages(req, video_as="video")
    part = message["content"][0]
    assert part["type"] == "video" and len(part["video"]) == 2
    assert all(not isinstance(f, str) for f in part["video"])  # frames, not "/clips/v.mp4"
    (message,) = to_hf_messages(req, video_as="frames")
    assert [p["type"] for p in message["content"]] == ["image", "image", "text"]
    # A clip with no decoded frames is refused: the backend would otherwise decode the file.
    only_path = request("p", images=0, video_path="/clips/v.mp4")
    with pytest.raises(ValueError, match="never re-decodes a clip file"):
        to_hf_messages(only_path, video_as="video")


def test_video_metadata_gives_real_timestamps() -> None:
    req = request("m", images=0, video_frames=4)
    content = req.messages[0]["content"]
    content[0].update(frame_indices=[0, 3, 6, 9], source_fps=30.0, source_frames=10)
    (part,) = video_parts(req)
    meta = video_metadata(part)
    assert meta["frames_indices"] == [0, 3, 6, 9] and meta["fps"] == 30.0
    assert meta["total_num_frames"] == 10 and part.timestamps() == [0.0, 0.1, 0.2, 0.3]
    # Frames built by hand (no positions): consecutive at the part's rate.
    bare = video_metadata(video_parts(request("n", images=0, video_frames=3))[0])
    assert bare["frames_indices"] == [0, 1, 2] and bare["fps"] == 2.0


def test_missing_model_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(BackendError, match="cannot load model"):
        create_backend("transformers", {"model": str(tmp_path / "no-such-model")})


def test_plain_prompt_format(model_dir) -> None:
    # Processors without a chat template (PaliGemma) get "<image> <image> text" strings.
    reqs = [
        request("a", images=2, generation=GREEDY),
        request("b", video_frames=3, images=0, generation=GREEDY),
    ]
    text, images = to_plain_prompt(reqs[0], "<image>")
    assert text == "<image> <image> did the robot succeed [sample:a]" and len(images) == 2
    plain = create_backend(
        "transformers", {"model": str(model_dir), "prompt_format": "plain", "batch_size": 2}
    )
    try:
        results = plain.generate(reqs)
    finally:
        plain.close()
    assert [type(r) for r in results] == [ModelResponse, ModelResponse]
    # Word-level tokens of the text, plus each image expanded to its placeholder tokens.
    assert results[0].input_tokens == 5 + 2 * tiny_vlm.IMAGE_TOKENS
    assert results[1].input_tokens == 5 + 3 * tiny_vlm.IMAGE_TOKENS


def test_server_options_are_translated_dropped_or_named() -> None:
    from failbench_hf.eval.backends.transformers_backend import options_from_served

    options, record = options_from_served(
        "vllm",
        {"send_video_as": "video_url", "model": "m", "gpu_memory_utilization": 0.8, "seed": 3},
        cuda_available=False,
    )
    assert options == {"video_as": "video", "model": "m", "device": "cpu"}
    assert record["dropped"] == ["gpu_memory_utilization", "seed"]
    options, record = options_from_served(
        "openai",
        {"base_url": "http://127.0.0.1:8000/v1", "api_key_env": "K", "image_detail": "low",
         "extra_body": {"chat_template_kwargs": {"enable_thinking": False}}},
        cuda_available=True,
    )  # fmt: skip
    assert options == {"chat_template_kwargs": {"enable_thinking": False}, "device": "cuda"}
    assert "http" not in str(record)  # names only
    assert options_from_served("vllm", {"tensor_parallel_size": 4}, cuda_available=True)[0] == {
        "device": "auto"
    }
    with pytest.raises(BackendError) as err:
        options_from_served(
            "openai",
            {"reasoning_effort": "high", "extra_body": {"min_p": 0.1}, "colour": 1},
            cuda_available=False,
        )
    message = str(err.value)
    assert "reasoning_effort" in message and "min_p" in message and "colour" in message


def test_a_served_detector_runs_here_with_one_override(model_dir, tmp_path) -> None:
    # gpt-4o's YAML names the OpenAI API; with backend=transformers its server options go.
    import json

    from failbench_hf.cli import main
    from failbench_hf.eval.predictions import read_predictions

    out = tmp_path / "run"
    args = f"backend=transformers,model={model_dir},generation.max_new_tokens=3"
    code = main(
        ["eval", "--task", "failbench_mini", "--detector", "gpt-4o", "--dataset", "mini",
         "--model-args", args, "--out", str(out), "--limit", "2", "--no-progress",
         "--prefetch-workers", "1"]
    )  # fmt: skip
    assert code == 0 and len(read_predictions(out)) == 2
    backend = json.loads((out / "config.json").read_text())["backend"]
    assert backend["translated_from"] == {
        "backend": "openai", "dropped": ["api_key_env"], "translated": {"device": "cpu"},
    }  # fmt: skip
    refused = main(
        ["eval", "--task", "failbench_mini", "--detector", "gpt-4o", "--dataset", "mini",
         "--model-args", f"{args},reasoning_effort=high", "--out", str(tmp_path / "r2"),
         "--limit", "1", "--no-progress"]
    )  # fmt: skip
    assert refused == 1
