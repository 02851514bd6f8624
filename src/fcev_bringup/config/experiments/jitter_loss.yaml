# Internet-like link: 250 ms base delay with normal jitter (20 ms) and 1 % Bernoulli
# loss in both directions, three seeds; no compensation vs. the sliding observer.
name: jitter_loss
description: Jittery, lossy link, three seeds (WLTC class 3b).
cycle: {name: wltc_class3b}
step_s: 0.01
recording_period_s: 0.1
link:
  model: jitter
  delay_s: 0.25
  jitter: {distribution: normal, std_s: 0.02}
  loss: {model: bernoulli, rate: 0.01}
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 1.0}
seeds: [1, 2, 3]
