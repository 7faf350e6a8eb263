from hipose_bop.cli import main

raise SystemExit(main())
