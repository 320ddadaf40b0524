"""Checkpoints that are not a plain model: a LoRA adapter (FailSense) and remote code (HY-Embodied).

The adapter is made offline with ``peft`` over the tiny PaliGemma2 checkpoint, its LoRA weights
set to non-zero values (peft starts ``lora_B`` at zero, which would make the adapter a no-op
and the test unable to tell whether it was applied). The bundled FailSense YAML is then run as
a user would, with the tiny base and adapter in place of the Hub ids.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import peft
import pytest

from failbench_hf.cli import main
from failbench_hf.eval.backends import registry
from failbench_hf.eval.backends.base import BackendError
from failbench_hf.eval.backends.registry import create_backend
from failbench_hf.eval.predictions import read_predictions

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def adapter_dir(family_dir, tmp_path_factory) -> Path:
    import torch
    from transformers import AutoModelForImageTextToText

    base = family_dir("paligemma2").path
    model = AutoModelForImageTextToText.from_pretrained(base)
    config = peft.LoraConfig(r=4, lora_alpha=8, target_modules=["q_proj", "v_proj"])
    lora = peft.get_peft_model(model, config)
    torch.manual_seed(1)
    with torch.no_grad():
        for name, param in lora.named_parameters():
            if "lora_" in name:
                param.normal_(0, 0.5)
    out = tmp_path_factory.mktemp("failsense-lora")
    lora.save_pretrained(out)
    assert (out / "adapter_config.json").is_file() and not (out / "config.json").exists()
    return out


def _weights(backend) -> dict:
    return {k: v.clone() for k, v in backend.model.state_dict().items() if "q_proj" in k}


def test_adapter_is_loaded_and_merged(family_dir, adapter_dir) -> None:
    base = str(family_dir("paligemma2").path)
    plain = create_backend("transformers", {"model": base})
    tuned = create_backend("transformers", {"model": base, "adapter": str(adapter_dir)})
    bare = create_backend("transformers", {"model": str(adapter_dir)})  # the adapter alone
    try:
        before, after, again = _weights(plain), _weights(tuned), _weights(bare)
        assert before.keys() == after.keys()  # merged: the base's own modules, no lora_ ones
        assert any(not (before[k] == after[k]).all() for k in before)
        assert all((after[k] == again[k]).all() for k in after)
        described = tuned.describe()
        assert described["adapter"] == str(adapter_dir) and described["base_model"] == base
        assert bare.describe()["base_model"] == base  # read from adapter_config.json
    finally:
        for b in (plain, tuned, bare):
            b.close()


def official_failsense_ids(processor, n_images: int, task: str) -> list[int]:
    """I-FailSense's own input for ``n_images`` images and ``task``: its prompt string
    (fabianandresgrob/I-FailSense@146cfde ``src/i_failsense/model.py`` ``process_input``:
    ``" ".join(["<image>"] * n) + " evaluate en " + task``), tokenised by the PaliGemma processor
    as its ``extract_features`` calls it (``processor(text=..., images=..., return_tensors="pt",
    padding="longest")``). Token ids do not depend on the pixels, so blank images stand in."""
    from PIL import Image

    prompt = " ".join(["<image>"] * n_images) + " evaluate en " + task
    images = [Image.new("RGB", (32, 32)) for _ in range(n_images)]
    out = processor(text=[prompt], images=[images], return_tensors="pt", padding="longest")
    return out["input_ids"][0].tolist()


def test_failsense_yaml_runs_with_its_adapter(family_dir, adapter_dir, tmp_path, monkeypatch):
    import datasets

    from failbench_hf.builder.mini import ensure_mini_dataset

    from .shown import Capture

    base = family_dir("paligemma2").path
    capture = Capture().install(monkeypatch)
    out = tmp_path / "run"
    args = f"model={base},adapter={adapter_dir},device=cpu,dtype=float32"
    code = main(
        ["eval", "--task", "failbench_mini", "--detector", "failsense-calvin-3b",
         "--dataset", "mini", "--model-args", args, "--out", str(out), "--limit", "6",
         "--no-progress"]
    )  # fmt: skip
    assert code == 0
    records = read_predictions(out)
    assert len(records) == 6 and all(r.output_tokens == 1 for r in records)  # one greedy token
    backend = json.loads((out / "config.json").read_text())["backend"]
    assert backend["adapter"] == str(adapter_dir) and backend["prompt_format"] == "plain"
    # Token for token, what the processor was given is what I-FailSense itself builds.
    rows = {
        r["sample_id"]: r for r in datasets.load_dataset(str(ensure_mini_dataset()), split="test")
    }
    assert capture.batches
    for batch in capture.batches:
        image_token = batch.processor.tokenizer.convert_tokens_to_ids("<image>")
        seq = batch.processor.image_seq_length
        for sid, ids, mask in zip(
            batch.sample_ids, batch.inputs["input_ids"], batch.inputs["attention_mask"], strict=True
        ):
            got = [t for t, m in zip(ids.tolist(), mask.tolist(), strict=True) if m]
            n_images = got.count(image_token) // seq
            views = rows[sid]["views"]
            assert n_images == sum(32 if v["media"] == "video" else 2 for v in views), sid
            want = official_failsense_ids(batch.processor, n_images, rows[sid]["instruction"])
            assert got == want, sid


def test_an_adapter_without_peft_names_the_extra_and_the_merged_form(
    family_dir, adapter_dir, monkeypatch
) -> None:
    real = registry.require

    def no_peft(module, **kwargs):
        if module == "peft":
            raise BackendError("the 'transformers' backend needs the 'peft' library")
        return real(module, **kwargs)

    monkeypatch.setattr(registry, "require", no_peft)
    with pytest.raises(BackendError, match=r"needs peft, or pass --model-args model=<a merged"):
        create_backend("transformers", {"model": str(adapter_dir)})


REMOTE_MODULE = """
import pathlib
pathlib.Path(__file__).with_name("CODE_WAS_RUN").write_text("yes")
from transformers import PretrainedConfig
class HyConfig(PretrainedConfig):
    model_type = "hy_embodied_tiny"
"""


def test_remote_code_is_refused_unless_asked(family_dir, tmp_path, capsys) -> None:
    ckpt = tmp_path / "hy"
    ckpt.mkdir()
    (ckpt / "configuration_hy.py").write_text(REMOTE_MODULE)
    (ckpt / "config.json").write_text(
        json.dumps(
            {
                "model_type": "hy_embodied_tiny",
                "architectures": ["HyForConditionalGeneration"],
                "auto_map": {
                    "AutoConfig": "configuration_hy.HyConfig",
                    "AutoModelForImageTextToText": "modeling_hy.HyForConditionalGeneration",
                },
            }
        )
    )
    out = tmp_path / "run"
    code = main(
        ["eval", "--task", "failbench_mini", "--detector", "hy-embodied-0.5", "--dataset",
         "mini", "--model-args", f"model={ckpt},device=cpu", "--out", str(out), "--limit", "1",
         "--no-progress"]
    )  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert "ships its own modelling code" in err and "trust_remote_code=true" in err
    assert "modeling_hy.HyForConditionalGeneration" in err
    assert not (ckpt / "CODE_WAS_RUN").exists()  # nothing of it was imported
    # An architecture transformers has, with an auto_map left to older code (some published
    # checkpoints keep one), loads with transformers' own classes; its code is not imported.
    known = shutil.copytree(family_dir("paligemma2").path, tmp_path / "with-auto-map")
    (known / "modeling_old.py").write_text(REMOTE_MODULE)
    config = json.loads((known / "config.json").read_text())
    config["auto_map"] = {"AutoModelForImageTextToText": "modeling_old.OldPaliGemma"}
    (known / "config.json").write_text(json.dumps(config))
    backend = create_backend("transformers", {"model": str(known)})
    try:
        assert backend.describe()["model_class"] == "PaliGemmaForConditionalGeneration"
    finally:
        backend.close()
    assert not (known / "CODE_WAS_RUN").exists()
