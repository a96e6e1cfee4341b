"""Pure control math (numpy/scipy/stdlib only): envelopes, USDE, critic, controller composition, baselines."""
