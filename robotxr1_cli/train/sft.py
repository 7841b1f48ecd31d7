"""``rxr sft``: supervised fine-tuning on chat data with TRL's SFTTrainer, LoRA or every weight.

The loss falls on the assistant's answer only (prompt / completion data).
Defaults are the paper's (LoRA r 16, alpha 16, lr 2e-4, 150 steps, batch 2 x
grad-accum 4, warm-up 5, weight decay 0.01, linear schedule); the tiny
model gets its own (``config.TINY_DEFAULTS``).
"""

from __future__ import annotations

import time

from robotxr1_cli.train.config import SFTRunConfig
from robotxr1_cli.train.data import sft_rows, to_dataset
from robotxr1_cli.train.runtime import (
    StepLog,
    common_args,
    load_model,
    quiet,
    quiet_datasets,
    save_final,
    start_run,
)


def run_sft(cfg: SFTRunConfig, progress=None) -> dict:
    """Fine-tune on the chat datasets with TRL's SFTTrainer, the loss on the answers only; returns the run summary.

    The data is read (and bad data fails) before the run folder or the model is touched.
    """
    from trl import SFTConfig, SFTTrainer

    t0 = time.perf_counter()
    rows = sft_rows(cfg.datasets)  # bad data fails before anything is created
    device, resume, out = start_run(cfg)
    quiet_datasets()
    model, tok, peft_config = load_model(cfg, device)
    args = SFTConfig(**common_args(cfg, device), per_device_train_batch_size=cfg.batch_size,
                     gradient_accumulation_steps=cfg.grad_accum, num_train_epochs=cfg.epochs, max_length=cfg.max_length,
                     completion_only_loss=True, packing=False)
    log = StepLog(out, cfg.max_steps, progress=progress)
    trainer = SFTTrainer(model=model, args=args, train_dataset=to_dataset(rows), processing_class=tok,
                         peft_config=peft_config, callbacks=[log.callback])
    quiet(trainer)
    result = trainer.train(resume_from_checkpoint=resume)
    summary = {"rows": len(rows), "steps": trainer.state.global_step, "train_loss": result.training_loss,
               "resumed_from": resume, "wall_seconds": round(time.perf_counter() - t0, 1)}
    return save_final(trainer, tok, cfg, summary) | summary
