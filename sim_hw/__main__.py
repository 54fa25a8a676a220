from sim_hw.cli import main

raise SystemExit(main())
