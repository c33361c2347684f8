# Alerting rules for isnet (docs/monitoring.md explains each).
# Checked in CI with `promtool check rules` and `promtool test rules
# isnet.rules.test.yml` (tests/suite/monitoring.rs).
groups:
  - name: isnet
    rules:
      - alert: IsnetGlobalTestFailed
        # v'Pv outside the two-sided chi-square band at alpha 0.05: the
        # observations and their weights disagree, somewhere.
        expr: isnet_global_test_passed == 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: 'isnet network {{ $labels.network }} fails the global test of v''Pv'
          description: 'Look at isnet_max_abs_w and the flagged residuals of the latest traverses; a blunder or a wrong control point is the usual cause.'
      - alert: IsnetInnovationTestFailed
        # The latest traverse did not fit the network it joined (its own
        # chi-square test at alpha 0.01, DESIGN.md section 6).
        expr: isnet_last_innovation_p_value < 0.01
        labels:
          severity: warning
        annotations:
          summary: 'the latest traverse of isnet network {{ $labels.network }} fails its innovation test'
          description: 'Check that traverse before more are posted on top of it; delete and re-post it once corrected.'
      - alert: IsnetSigma0SquaredOutOfBand
        # A wide band that the chi-square test does not give: with thousands
        # of degrees of freedom the global test's band narrows to a few per
        # cent around 1, while sigma0^2 below 0.5 or above 2 means the a
        # priori weights (drift rates, control sigmas) are off by a factor.
        expr: isnet_sigma0_squared < 0.5 or isnet_sigma0_squared > 2
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: 'sigma0^2 of isnet network {{ $labels.network }} is outside 0.5 to 2'
          description: 'The stochastic model does not fit the survey; revisit the network model before trusting its sigmas.'
      - alert: IsnetIngestLatencyHigh
        # 95 % of traverse posts answered within 5 s is what a crew posting
        # from the field needs; national networks take about 1 s a post.
        expr: >
          histogram_quantile(0.95, sum by (le) (rate(isnet_http_request_duration_seconds_bucket{method="POST", route="/v1/networks/{network}/traverses"}[5m]))) > 5
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: 'isnet takes more than 5 s to ingest a traverse (95th percentile)'
          description: 'Look at the size of the networks (isnet_stations) and at the machine; docs/performance.md gives the expected times.'
